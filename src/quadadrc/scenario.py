"""Scenarios as data: the public functions over :mod:`quadadrc.config`.

The schemas and conversions live in :mod:`quadadrc.config.scenario` (the paper model,
``plant.model = "paper"``) and :mod:`quadadrc.config.flight` (the flight experiment,
``plant.model = "rigid"``), both built on the one outer-loop specification
(:class:`quadadrc.config.outer.OuterLoopSpec`). This module keeps the names callers use.

Examples
--------
>>> scn = load_scenario("scenarios/paper-sim.toml", ["run.duration_s=3"])  # doctest: +SKIP
>>> cfg = core_config(scn, "adrc")                                         # doctest: +SKIP
>>> quadadrc.core.simulate(cfg)                                            # doctest: +SKIP
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from quadadrc import CONTROLLERS
from quadadrc.config import base
from quadadrc.config.flight import (NO_WIND_RUN, WIND_RUN, FlightScenarioSpec, check_flight_with_core, flight_config,
                                    flight_variants)
from quadadrc.config.flight import RENAMED as _FLIGHT_RENAMED
from quadadrc.config.outer import observer_gains
from quadadrc.config.scenario import (RENAMED, ScenarioError, ScenarioSpec, check_with_core, core_config, is_flight,
                                      load_scenario, read_scenario, validate_scenario)

__all__ = [
    "CONTROLLERS", "ScenarioError", "Scenario", "FlightScenario", "ScenarioSpec", "FlightScenarioSpec",
    "load_scenario", "parse_overrides", "apply_overrides", "validate_scenario", "core_config", "check_with_core",
    "observer_gains", "flight_config", "flight_variants", "check_flight_with_core", "is_flight", "current_key",
    "read_scenario", "WIND_RUN", "NO_WIND_RUN",
]

#: The schemas under their former names.
Scenario = ScenarioSpec
FlightScenario = FlightScenarioSpec

_RENAMED = tuple(dict.fromkeys(RENAMED + _FLIGHT_RENAMED))


def current_key(key: str) -> str:
    """The current dotted key of a scenario field given by an old name (else ``key``)."""
    return base.rename_key(key, _RENAMED)


def parse_overrides(items: Sequence[str]) -> list[tuple[list[str], Any]]:
    """Parse ``a.b.c=value`` strings (:func:`quadadrc.config.base.parse_overrides`).

    Raises
    ------
    ScenarioError
        An item without ``=`` or with an empty key.
    """
    return base.parse_overrides(items, ScenarioError)


def apply_overrides(data: dict, overrides: Sequence[tuple[list[str], Any]]) -> dict:
    """Set each override in the raw scenario mapping (:func:`quadadrc.config.base.apply_overrides`);
    keys by an old name (:data:`quadadrc.config.scenario.RENAMED`) set the new field.

    Raises
    ------
    ScenarioError
        A path that walks through a value that is neither a table nor a list.
    """
    items = [(current_key(".".join(path)).split("."), value) for path, value in overrides]
    return base.apply_overrides(data, items, ScenarioError)


def _read_toml(path: Path) -> dict:
    """A scenario file's raw mapping, ``extends`` resolved and old names renamed."""
    return base.read_toml_extends(Path(path), ScenarioError, prepare=base.renamer(_RENAMED, ScenarioError, []))
