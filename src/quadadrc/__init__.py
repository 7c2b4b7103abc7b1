"""quadadrc: linear ADRC with GPIO observers for quadrotor trajectory tracking.

The numeric core is C (``core/``), bound with cffi as ``quadadrc._core``; the typed
classes are in :mod:`quadadrc.core`. Names resolve lazily, so sub-packages that need no
compiled code (``quadadrc.msp``) import without it.
"""
from __future__ import annotations

__version__ = "0.1.0"

#: Controller names a scenario may define; each selects the same outer and attitude law.
#: Kept here, free of imports, so ``quadadrc --help`` lists them without loading the
#: core, NumPy or pydantic (:mod:`quadadrc.scenario` re-exports it).
CONTROLLERS: tuple[str, ...] = ("adrc", "ct", "pid")

_CORE_NAMES = {
    "CoreError", "ConfigError", "GPIO", "AdrcZ", "AdrcXY", "AttitudeAdrc", "ContinuousTwisting",
    "RobustExactDifferentiator", "Pid", "OuterLoop", "PaperPlant", "Reference", "SimResult", "simulate",
    "simulate_batch", "gpio_gains_hurwitz", "gpio_gains_bandwidth", "angle_references",
    "xy_accel_from_angles", "smooth_step", "SIGNALS",
}
#: The outer loop as a library (:mod:`quadadrc.controller`).
_CONTROLLER_NAMES = {"Controller", "Pose", "ReferenceSample", "ControlOutput", "Estimates", "ControllerError"}


def __getattr__(name: str):
    if name in _CORE_NAMES:
        from quadadrc import core

        return getattr(core, name)
    if name in _CONTROLLER_NAMES:
        from quadadrc import controller

        return getattr(controller, name)
    raise AttributeError(f"module 'quadadrc' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _CORE_NAMES | _CONTROLLER_NAMES)
