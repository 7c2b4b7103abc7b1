"""Subcommands of the real-time side: ``fly``, ``replay``, ``plot``, ``export``, ``betaflight-config``,
``identify``.

Registered in :data:`quadadrc.cli.SUBCOMMANDS`; each handler imports its runtime module
only when run, so ``quadadrc --help`` stays fast.
"""
from __future__ import annotations

import argparse
import contextlib
import re
import signal
import sys
import threading
from pathlib import Path

EXIT_OK, EXIT_WRITE_FAILED, EXIT_USAGE = 0, 1, 2

_FLY_EPILOG = """\
examples:
  quadadrc fly examples/lab-paper.toml                 # fly until Ctrl-C or a failsafe
  quadadrc fly examples/lab-paper.toml --duration 30   # land after 30 s of flight
  quadadrc fly LAB.toml --set rates.loop_hz=250 --log flights/today.qlog
  quadadrc fly LAB.toml --live                         # watch in Foxglove: ws://127.0.0.1:8765

--live [PORT] serves the flight to Foxglove over WebSocket on localhost (its own
process, fed without blocking: rows it cannot take are dropped and counted, never
waited for); a port that cannot be bound is exit 2 before anything is flown.

Ctrl-C (SIGINT) or SIGTERM disarms at once; SIGHUP (the terminal went away) lands
(under nohup, which ignores SIGHUP, the flight goes on).
Exit codes: 0 ended disarmed, 1 ended disarmed after a component failed (the failsafe
held and landed; the log's fault events say which), 2 invalid configuration (nothing
flown, nothing written), 130 killed by Ctrl-C or SIGTERM.
"""

_REPLAY_EPILOG = """\
examples:
  quadadrc replay flights/today.qlog                   # same controller: must reproduce the setpoints
  quadadrc replay flights/today.qlog --out replayed.qlog
  quadadrc replay flights/today.qlog --out replayed.qlog --force   # replace an earlier replay

--out is never the input log (same path, symbolic or hard link) and an existing file
is replaced only with --force; it is written to a temporary file, fsynced and renamed,
so after any signal it is either complete or absent.

Exit codes: 0 every airborne iteration was checked and reproduces the logged setpoints,
3 a checked iteration differs, 4 nothing differs but part of the flight could not be
checked (the log is truncated, fails a CRC or has gaps; or nothing was airborne; the
report says which parts), 2 unusable log or output location (nothing written),
1 the output could not be written, 130/143 interrupted by SIGINT/SIGTERM.
"""

_PLOT_EPILOG = """\
examples:
  quadadrc plot flights/today.qlog                     # figures into flights/today-figures/
  quadadrc plot flights/today.qlog --out figs --pdf
  quadadrc plot flights/today.qlog --out figs --force  # replace figures already there

The output directory is checked before the log is read; existing figures are replaced
only with --force, each figure is written to a temporary file and renamed (complete or
absent after any signal), and nothing is written outside DIR. Problems the reader found
in the log (truncation, CRC failures, gaps) are printed as warnings.

Exit codes: 0 figures written, 2 unusable log or output directory (nothing written),
1 a figure could not be drawn or written (the others were), 130/143 interrupted by
SIGINT/SIGTERM.
"""

_EXPORT_EPILOG = """\
examples:
  quadadrc export logs/lab-paper-20261215-143000.qalog --to mcap   # → logs/lab-paper-….mcap
  quadadrc export out/paper-sim --to mcap --out paper-sim.mcap     # ADRC, CT, PID under /adrc, /ct, /pid
  quadadrc export out/paper-flight-wind/wind --to mcap --rate 100  # at most 100 rows per second

Open the file in Foxglove with the layout examples/foxglove-layout.json (3-D panel: the
drone, the reference and its path, the fan's cone; plots of the setpoints, estimates,
disturbance estimates, RC and timing; the safety log). Message times are the log's own
times. A damaged or truncated log exports every record the reader recovers and lists
what it skipped. The file is written beside itself and renamed (complete or absent).

Exit codes: 0 exported, 4 exported but part of the input could not be read (listed),
2 unusable input or output (nothing written; an existing --out needs --force),
130/143 interrupted (nothing written). Needs pip install 'quadadrc[foxglove]'.
"""

_BF_EPILOG = """\
examples:
  quadadrc betaflight-config examples/lab-paper.toml > bf-cli.txt
  # paste the lines into the CLI tab of Betaflight Configurator, then `save`
"""


def _load_lab(path: str, overrides: list[str]):
    from quadadrc.runtime.labconfig import LabConfigError, load_lab_config

    try:
        return load_lab_config(path, overrides)
    except LabConfigError as exc:
        sys.stderr.write(f"{exc}\n")
        return None
    except OSError as exc:
        sys.stderr.write(f"cannot read {path}: {exc.strerror or exc}\n")
        return None


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", "-s", metavar="KEY=VALUE", dest="overrides", action="append", default=[],
                   help="override a LAB.toml value, e.g. --set rates.loop_hz=250 (repeatable)")


def add_fly(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc fly``."""
    p = subparsers.add_parser(
        "fly", help="fly the outer ADRC loop in real time: motion capture in, Betaflight MSP out",
        description="Run the outer ADRC loop at the configured rate (200 Hz by default): pose from the "
                    "configured source, setpoints over MSP to a Betaflight flight controller, with "
                    "preflight checks, arming, failsafes and a crash-safe flight log.",
        epilog=_FLY_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("lab", metavar="LAB.toml", help="lab configuration, e.g. examples/lab-paper.toml")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="flight time before an automatic landing (default: until Ctrl-C or a failsafe)")
    p.add_argument("--log", type=Path, default=None, metavar="FILE", help="flight log (default: the config's log.path)")
    add_live_option(p, "during the flight")
    _add_set(p)
    p.add_argument("--quiet", "-q", action="store_true", help="only warnings and errors")
    p.set_defaults(func=run_fly_cmd)


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a port number (0-65535; 0: any free port)")
    return port


def add_live_option(p: argparse.ArgumentParser, when: str) -> None:
    """``--live [PORT]``: a Foxglove WebSocket server on localhost (default port 8765)."""
    p.add_argument("--live", nargs="?", type=_port, const=8765, default=None, metavar="PORT",
                   help=f"serve a live view {when} to Foxglove over WebSocket on localhost:PORT (default 8765; "
                        "needs pip install 'quadadrc[foxglove]')")


def run_fly_cmd(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc fly``."""
    if args.duration is not None and not args.duration > 0:
        sys.stderr.write(f"--duration must be a positive number of seconds, got {args.duration}\n")
        return EXIT_USAGE
    cfg = _load_lab(args.lab, args.overrides)
    if cfg is None:
        return EXIT_USAGE
    from quadadrc.runtime.loop import run_fly

    return run_fly(cfg, duration_s=args.duration, quiet=args.quiet, log_path=args.log, live_port=args.live)


def add_replay(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc replay``."""
    p = subparsers.add_parser(
        "replay", help="re-run the controller on a flight log's recorded poses",
        description="Feed a flight log's recorded poses and references to a fresh outer loop with the "
                    "logged controller parameters, as fast as possible, and compare its setpoints with "
                    "the logged ones.",
        epilog=_REPLAY_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="a flight log written by `quadadrc fly`")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="write the replayed commands as a new log")
    p.add_argument("--force", action="store_true", help="replace an existing --out file (never the input)")
    p.add_argument("--quiet", "-q", action="store_true", help="no report")
    p.set_defaults(func=run_replay_cmd)


@contextlib.contextmanager
def _sigterm_exits():
    """SIGTERM before the job's own handlers are in place (while its modules import)
    exits 143 without a traceback; Ctrl-C there is :func:`quadadrc.cli.main`'s 130."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, _frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_replay_cmd(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc replay``."""
    with _sigterm_exits():
        from quadadrc.runtime.replay import run_replay

        return run_replay(args.log, out_path=args.out, quiet=args.quiet, force=args.force)


def add_plot(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc plot``."""
    p = subparsers.add_parser(
        "plot", help="draw the simulator's figures from a flight log",
        description="Draw a flight log's figures: 3-D path against the reference, position errors, "
                    "orientation, estimated disturbances, setpoints and RC microseconds, timing and state.",
        epilog=_PLOT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="a flight log written by `quadadrc fly`")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output directory (default: LOG-figures/)")
    p.add_argument("--pdf", action="store_true", help="also write PDF")
    p.add_argument("--force", action="store_true", help="replace figures already in DIR")
    p.set_defaults(func=run_plot_cmd)


def _default_figure_dir(log_path: Path) -> Path:
    """``LOG-figures`` beside the log, the stem reduced to letters, digits, ``._-``."""
    stem = re.sub(r"[^A-Za-z0-9._-]", "_", log_path.stem).lstrip(".") or "flight"
    return log_path.with_name(f"{stem}-figures")


def run_plot_cmd(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc plot``."""
    with _sigterm_exits():
        return _plot(args)


def _plot(args: argparse.Namespace) -> int:
    from quadadrc.runtime.flightlog import FlightLogError, read_flight_log
    from quadadrc.interrupts import Interrupted, abort_on_signals
    from quadadrc.runtime.logtools import FIGURE_STEMS, OutputError, check_output_dir, plot_flight_log

    log_path = Path(args.log)
    formats = ("png", "pdf") if args.pdf else ("png",)
    out = args.out or _default_figure_dir(log_path)
    try:
        with abort_on_signals():
            check_output_dir(out, [f"{s}.{f}" for s in FIGURE_STEMS for f in formats], (log_path,), args.force)
            log = read_flight_log(log_path)
            for problem in log.header["reader"]["problems"]:
                sys.stderr.write(f"warning: {log_path}: {problem}\n")
            failures: list = []
            paths = plot_flight_log(log, out, formats=formats, force=True, failures=failures)
    except (OutputError, FlightLogError, ValueError) as exc:   # ValueError: a log without t_s
        sys.stderr.write(f"cannot plot {args.log}: {exc}\n")
        return EXIT_USAGE
    except Interrupted as exc:
        sys.stderr.write(f"plot interrupted by {exc}\n")
        return exc.exit_code
    except OSError as exc:
        sys.stderr.write(f"cannot plot {args.log}: {exc}\n")
        return EXIT_WRITE_FAILED
    for p in paths:
        print(p)
    for stem, message in failures:
        sys.stderr.write(f"cannot draw {stem}: {message}\n")
    return EXIT_WRITE_FAILED if failures else EXIT_OK


def add_export(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc export``."""
    p = subparsers.add_parser(
        "export", help="a flight log or simulation runs to MCAP for Foxglove",
        description="Export a flight log (.qalog) or simulation runs (a run directory, or an output "
                    "directory of `quadadrc simulate`) to an MCAP file with Foxglove's well-known schemas.",
        epilog=_EXPORT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="LOG_OR_RUN_DIR", help="a flight log, a run or an output directory")
    p.add_argument("--to", choices=["mcap"], default="mcap", help="output format (default: mcap)")
    p.add_argument("--out", "-o", type=Path, default=None, metavar="FILE",
                   help="output file (default: LOG.mcap beside a log, DIR.mcap beside a directory)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="at most HZ rows per second of log time (default: every row)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file (never the input)")
    p.add_argument("--quiet", "-q", action="store_true", help="only warnings and errors")
    p.set_defaults(func=run_export_cmd)


EXIT_INCOMPLETE = 4


def run_export_cmd(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc export``."""
    from quadadrc.interrupts import abort_on_signals

    try:
        from quadadrc.export.mcap import ExportError, describe, export_mcap
        with abort_on_signals():
            report = export_mcap(args.source, args.out, force=args.force, rate_hz=args.rate)
    except ImportError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except ExportError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_USAGE
    except OSError as exc:
        sys.stderr.write(f"error: writing {args.out or 'the MCAP file'}: {exc.strerror or exc}; nothing written\n")
        return EXIT_USAGE
    lines = describe(report)
    for line in lines:
        if line.startswith("warning:"):
            sys.stderr.write(line + "\n")
        elif not args.quiet:
            print(line)
    return EXIT_OK if report.complete else EXIT_INCOMPLETE


def add_betaflight_config(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc betaflight-config``."""
    p = subparsers.add_parser(
        "betaflight-config", help="print the Betaflight CLI lines matching a LAB.toml",
        description="Print the Betaflight CLI lines to paste into the flight controller: receiver over "
                    "MSP or MSP override, ARM and ANGLE aux modes, serial update rate, linear rates and "
                    "the angle limit matching the stick mapping, then save.",
        epilog=_BF_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("lab", metavar="LAB.toml", help="lab configuration")
    _add_set(p)
    p.set_defaults(func=run_betaflight_config_cmd)


def run_betaflight_config_cmd(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc betaflight-config``."""
    cfg = _load_lab(args.lab, args.overrides)
    if cfg is None:
        return EXIT_USAGE
    from quadadrc.runtime.betaflight_cli import betaflight_cli_lines

    for line in cfg.warnings:      # on stderr: stdout is the CLI text to paste
        sys.stderr.write(f"warning: {line}\n")
    print("\n".join(betaflight_cli_lines(cfg)))
    return EXIT_OK


_IDENTIFY_EPILOG = """\
examples:
  quadadrc identify logs/lab-paper-<stamp>.qalog      # fit the attitude loop of a flight
  quadadrc identify scenarios/paper-flight.toml       # fly the scenario in silico and fit it
  quadadrc identify scenarios/paper-flight.toml --betaflight-like   # its flight controller alone
  quadadrc identify --plan --hover 0 0 1              # an excitation flight (stepped sines)

Prints an [inner_loop_model] table (tau_s, delay_s, latency_s) to paste into LAB.toml,
each axis's fit (VAF, residual) as comments, and, when the source carries its outer-loop
gains, their delay margin against the fitted model (quadadrc.margin) with gains that
meet --required-margin-ms when they fall short. Exit codes: 0 fitted, 2 unusable source.
"""


def add_identify(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc identify``."""
    p = subparsers.add_parser(
        "identify", help="fit the attitude loop (angle setpoint -> angle) as first order plus delay",
        description="Fit theta/theta* = exp(-sT)/(tau s + 1) per axis from a flight log or an in-silico "
                    "flight, measure the pose latency, and check the outer loop's delay margin.",
        epilog=_IDENTIFY_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="LOG_OR_SCENARIO", nargs="?", help="a `quadadrc fly` log or a flight scenario")
    p.add_argument("--plan", action="store_true", help="print an excitation flight's reference segments instead")
    p.add_argument("--hover", type=float, nargs=3, default=(0.0, 0.0, 1.0), metavar=("X", "Y", "Z"),
                   help="hover point of --plan (m)")
    p.add_argument("--betaflight-like", action="store_true",
                   help="(scenario) measure the Betaflight-like loop alone with 3 degree doublets")
    p.add_argument("--required-margin-ms", type=float, default=25.0, help="delay margin to meet (default 25)")
    p.add_argument("--json", action="store_true", help="the fits as JSON")
    p.set_defaults(func=run_identify_cmd)


def run_identify_cmd(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc identify``."""
    from quadadrc.identify import run_identify

    return run_identify(args.source, plan=args.plan, betaflight_like=args.betaflight_like, as_json=args.json,
                        required_margin_s=args.required_margin_ms / 1000.0, hover_m=args.hover)


RUNTIME_SUBCOMMANDS = [add_fly, add_replay, add_plot, add_export, add_betaflight_config, add_identify]
