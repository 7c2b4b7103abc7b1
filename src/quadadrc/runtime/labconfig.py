"""LAB.toml: the public functions over :mod:`quadadrc.config.lab`.

The schema, its checks and conversions live in :mod:`quadadrc.config.lab`; its
``[outer_loop]`` is the scenarios' :class:`quadadrc.config.outer.OuterLoopSpec`. This
module keeps the names the runtime and its callers use.

Examples
--------
>>> cfg = load_lab_config("examples/lab-paper.toml", ["limits.tilt_limit_rad=0.6"])  # doctest: +SKIP
>>> limits = safety_limits(cfg); smap = stick_map(cfg); params = outer_params(cfg)  # doctest: +SKIP
"""
from __future__ import annotations

import numpy as np

from quadadrc.config.lab import (HOVER_FRACTION_MAX, HOVER_FRACTION_WARN, MOCAP_SYSTEMS, RENAMED, LabConfigError,
                                 LabConfigSpec, LimitsSpec, lab_checks, load_lab_config, outer_params, safety_limits,
                                 split_host_port, stick_map, stick_map_fields, validate_lab_config)
from quadadrc.config.outer import hold_bias_per_speed
from quadadrc.config.outer import observer_poles as _poles
from quadadrc.config.reference import FlightPlanSpec

__all__ = [
    "LabConfigError", "LabConfig", "LabConfigSpec", "load_lab_config", "validate_lab_config", "safety_limits",
    "stick_map", "stick_map_fields", "outer_params", "MOCAP_SYSTEMS", "ReferenceSpec", "lab_checks",
    "hold_bias_per_speed", "observer_poles", "HOVER_FRACTION_MAX", "HOVER_FRACTION_WARN", "RENAMED",
    "split_host_port", "Limits",
]

#: The schemas under their former names.
LabConfig = LabConfigSpec
Limits = LimitsSpec
ReferenceSpec = FlightPlanSpec


def observer_poles(cfg: LabConfigSpec, axis: str = "x") -> np.ndarray:
    """Magnitudes |s_i| of one axis's designed continuous observer error poles (rad/s), eq. (10)."""
    return _poles(getattr(cfg.outer_loop.observer, axis).gains())
