"""Resource report of the core on the Cortex-M4F (printed by `make mcu-report`).

From the single-precision ARM build (core/build/arm, -O2 -ffunction-sections -fstack-usage),
the linked QEMU image (core/build/mcu/quadadrc-m4f.elf) and its output (qemu.out):
  * code size: the outer loop alone (every function qa_outer_step and qa_outer_init
    reach in the linked image, libm included) and the whole core (every object's text);
  * static RAM per vehicle: sizeof(qa_outer) and of the firmware task, as the image
    printed them;
  * worst stack depth of qa_outer_step: the deepest path of the call graph (bl/b.w
    targets in the disassembly), each function's frame from GCC's .su file when it has
    one, else from its prologue (push/stmdb, vpush, sub sp);
  * instructions per qa_outer_step: QEMU runs with -icount shift=0 (the virtual clock
    advances 1 ns per executed instruction); the image reads SysTick around every call
    and calibrates ticks against a loop of known length. That is an instruction count,
    not a cycle count: QEMU models no pipeline, wait state or FPU latency.
"""
import argparse
import collections
import re
import subprocess
from pathlib import Path

MHZ = 168.0


def run(*cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def functions(objdump, elf):
    """name -> (size in bytes, frame bytes from the prologue, set of callees)."""
    text = run(objdump, "-d", "--no-show-raw-insn", elf)
    funcs = {}
    name = None
    for line in text.splitlines():
        m = re.match(r"^([0-9a-f]+) <([^>]+)>:$", line)
        if m:
            name = m.group(2)
            funcs[name] = {"frame": 0, "calls": set(), "prologue": True}
            continue
        if name is None or not line.strip():
            continue
        f = funcs[name]
        ins = line.split("\t")[1:] if "\t" in line else []
        op = ins[0].strip() if ins else ""
        args = ins[1] if len(ins) > 1 else ""
        if f["prologue"]:
            if op in ("push", "stmdb") and "sp" in args or op == "push":
                f["frame"] += 4 * len(re.findall(r"r\d+|lr|fp|ip", args.split("{")[-1]))
            elif op == "vpush":
                regs = re.findall(r"d(\d+)(?:-d(\d+))?", args)
                f["frame"] += sum(8 * (int(b or a) - int(a) + 1) for a, b in regs)
            elif op.startswith("sub") and args.startswith("sp, ") and "#" in args:
                f["frame"] += int(re.search(r"#(\d+)", args).group(1))
            elif op.startswith("b") or op.startswith("ldr") and "pc" in args:
                f["prologue"] = False
        m = re.search(r"<([^>+]+)>", args)
        if op in ("bl", "blx") and m:
            f["calls"].add(m.group(1))
        elif op in ("b.w", "b") and m and m.group(1) != name:  # tail call
            f["calls"].add(m.group(1))
    sizes = {}
    for line in run("arm-none-eabi-nm", "--size-sort", "-S", elf).splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tTwW":
            sizes[parts[3]] = int(parts[1], 16)
    return funcs, sizes


def su_frames(build):
    frames = {}
    for su in Path(build, "arm").glob("*.su"):
        for line in su.read_text().splitlines():
            loc, size, _kind = line.split("\t")
            frames[loc.split(":")[-1]] = int(size)
    return frames


def reachable(funcs, root):
    seen, todo = set(), [root]
    while todo:
        f = todo.pop()
        if f in seen or f not in funcs:
            continue
        seen.add(f)
        todo.extend(funcs[f]["calls"])
    return seen


def deepest(funcs, frames, root, path=()):
    """(bytes, path) of the deepest stack below root (the call graph has no recursion here)."""
    if root in path:
        raise ValueError(f"recursion through {root}")
    own = max(frames.get(root, 0), funcs[root]["frame"]) if root in funcs else frames.get(root, 0)
    best = (0, ())
    for callee in funcs.get(root, {}).get("calls", ()):
        if callee in funcs:
            best = max(best, deepest(funcs, frames, callee, path + (root,)))
    return own + best[0], (root,) + best[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build")
    ap.add_argument("--objdump", default="arm-none-eabi-objdump")
    ap.add_argument("--size", default="arm-none-eabi-size")
    a = ap.parse_args()
    elf = str(Path(a.build, "mcu", "quadadrc-m4f.elf"))
    out = Path(a.build, "mcu", "qemu.out").read_text().splitlines()
    funcs, sizes = functions(a.objdump, elf)
    frames = su_frames(a.build)

    objs = sorted(str(p) for p in Path(a.build, "arm").glob("*.o"))
    table = [line.split() for line in run(a.size, *objs).splitlines()[1:]]
    core_text = sum(int(t[0]) for t in table)
    core_data = sum(int(t[1]) + int(t[2]) for t in table)
    outer_obj = next(int(t[0]) for t in table if t[-1].endswith("outer_loop.o"))
    loop_funcs = reachable(funcs, "qa_outer_step") | reachable(funcs, "qa_outer_init")
    loop_code = sum(sizes.get(f, 0) for f in loop_funcs)
    step_funcs = reachable(funcs, "qa_outer_step")
    step_code = sum(sizes.get(f, 0) for f in step_funcs)
    lib = sorted(f for f in step_funcs if f.endswith("f") and not f.startswith("qa_"))

    sz = dict(re.findall(r"(\w+) (\d+)", next(line for line in out if line.startswith("FW_SIZES"))[9:]))
    calib = int(re.search(r"CALIB (\d+) ticks for (\d+)", "\n".join(out)).group(1))
    calib_insns = int(re.search(r"CALIB (\d+) ticks for (\d+)", "\n".join(out)).group(2))
    fw = re.search(r"FW_COUNT ticks (\d+) systick_task (\d+) systick_step (\d+)", "\n".join(out))
    n, t_task, t_step = (int(g) for g in fw.groups())
    per_tick = calib_insns / calib
    insns_step = t_step * per_tick / n
    insns_task = t_task * per_tick / n
    stack, path = deepest(funcs, frames, "qa_outer_step")

    print("quadadrc on a Cortex-M4F (arm-none-eabi-gcc -O2, single precision, fpv4-sp-d16)")
    print(f"  code, outer loop alone   : {loop_code} B (qa_outer_init + qa_outer_step and all they call, "
          f"libm included; {step_code} B for qa_outer_step's own closure; outer_loop.o {outer_obj} B)")
    print(f"  code, whole core         : {core_text} B text in {len(objs)} objects ({core_data} B data+bss: none "
          "is static state)")
    print(f"  static RAM per vehicle   : sizeof(qa_outer) = {sz['outer']} B "
          f"(qa_fw_task {sz['task']} B; qa_outer_params {sz['params']} B of it)")
    print(f"  worst stack, qa_outer_step: {stack} B via {' -> '.join(path)}")
    print(f"  libm on the step's path  : {', '.join(lib) or 'none'}")
    print(f"  instructions per step    : {insns_step:.0f} per qa_outer_step ({insns_task:.0f} per firmware "
          f"tick), mean over {n} steps of the paper run")
    print(f"    (QEMU -icount shift=0: an instruction count, not cycles; SysTick resolution "
          f"{per_tick:.0f} instructions per reading)")
    lo, hi = insns_step / (MHZ * 1e6) * 1e6, 1.5 * insns_step / (MHZ * 1e6) * 1e6
    print(f"  time per step at {MHZ:.0f} MHz: {lo:.1f} µs at 1 cycle per instruction, {hi:.1f} µs at 1.5 "
          f"(FPU loads, VDIV/VSQRT 14 cycles, flash wait states): {100 * hi / 5000:.2f} % of a 200 Hz period")


if __name__ == "__main__":
    main()
