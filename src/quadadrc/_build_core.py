"""cffi build script: the C core (core/src/*.c) compiled into ``quadadrc._core``.

The cdef is the public headers run through the C preprocessor with ``QUADADRC_CDEF``
defined, so cffi sees exactly the declarations the library is compiled with (double
precision, no system headers). Run by ``pip install`` through ``setup.py``.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from cffi import FFI

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "core"
UMBRELLA = CORE / "include" / "quadadrc" / "quadadrc.h"


def _preprocessed_cdef() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        sys.exit("quadadrc build: no C compiler found (install gcc, e.g. `apt-get install gcc`)")
    out = subprocess.run(
        [cc, "-E", "-P", "-DQUADADRC_CDEF", f"-I{CORE / 'include'}", str(UMBRELLA)],
        check=True, capture_output=True, text=True,
    ).stdout
    # integer constants (array bounds etc.) stay visible to Python as ffi/lib constants
    consts = []
    included = re.findall(r'#include "quadadrc/(\w+\.h)"', UMBRELLA.read_text())
    for header in (CORE / "include" / "quadadrc" / h for h in included):
        for m in re.finditer(r"^#define\s+(QA_[A-Z0-9_]+)\s+(\d+)\s*$", header.read_text(), re.M):
            consts.append(f"#define {m.group(1)} {m.group(2)}")
    return out + "\n" + "\n".join(consts) + "\n"


#: host-only functions of src/quadadrc/_batch_host.c (the batch at the CPU's vector width;
#: levels 0 baseline, 1 AVX2, 2 AVX-512)
HOST_CDEF = """
int qa_host_simd_level(void);
int qa_host_simd_avx2(void);
int qa_host_sim_batch(const qa_sim_config *c, int n, qa_sim_summary *summaries);
int qa_host_sim_batch_level(const qa_sim_config *c, int n, qa_sim_summary *summaries, int level);
"""

ffibuilder = FFI()
ffibuilder.cdef(_preprocessed_cdef() + HOST_CDEF)
ffibuilder.set_source(
    "quadadrc._core",
    '#include "quadadrc/quadadrc.h"\n',
    sources=[str(p.relative_to(ROOT)) for p in sorted((CORE / "src").glob("*.c"))]
    + ["src/quadadrc/_batch_host.c", "src/quadadrc/_batch_avx512.c"],
    include_dirs=[str(CORE / "include")],
    # -O3 vectorises the lane loops of sim_batch.c with the baseline SIMD of the target
    # (SSE2 on x86-64: no -march, so the wheel runs on any x86-64); -fno-trapping-math lets
    # the compiler if-convert their selects. Neither changes a value (no -ffast-math, and
    # -std=c99 keeps -ffp-contract=off: no fused multiply-adds).
    extra_compile_args=["-std=c99", "-O3", "-fno-math-errno", "-fno-trapping-math", "-Wall", "-Wextra",
                        "-Wno-unused-parameter"],
    libraries=["m"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
