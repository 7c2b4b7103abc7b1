"""The Betaflight CLI lines a user pastes (Configurator → CLI) so the flight controller
matches a LAB.toml: receiver / MSP override, aux modes, serial task rate, linear rates
matching the stick map, angle limit, ``save``.

Facts used (checked against Betaflight's source, 4.5 / master):

* ``aux`` syntax (``src/main/cli/cli.c``, ``cliAux``/``printAux``):
  ``aux <slot> <permanentId> <auxChannelIndex> <startUs> <endUs> <logic> <linkedTo>``,
  ``auxChannelIndex`` 0 = AUX1 (RC channel 5); ranges in µs, 900 … 2100 in steps of 25;
  logic 0 = OR, 1 = AND; linkedTo 0 = none.
* Permanent box ids (``src/main/msp/msp_box.c``): ARM = 0, ANGLE = 1, MSP OVERRIDE = 50.
  The MSP OVERRIDE box exists only when ``msp_override_channels_mask`` is non-zero and
  the firmware was built with ``USE_RX_MSP_OVERRIDE``.
* ``msp_override_channels_mask`` (u32, bit i = RC channel i, 0 = roll in AETR order).
* ``serial_update_rate_hz`` (100 … 2000; default 100): one MSP command per serial task
  run, so a 200 Hz stream needs ≥ 500 (DESIGN.md).
* Rates: ``rates_type`` (BETAFLIGHT, RACEFLIGHT, KISS, ACTUAL, QUICK), ``roll_rc_rate``,
  ``roll_srate``, ``roll_expo`` (and pitch, yaw), ``roll_rate_limit`` …; ``deadband``,
  ``yaw_deadband``.
* Angle limit: ``angle_limit`` (10 … 85) in 4.5 and later; ``level_angle_limit`` in 4.3/4.4.
* Receiver: ``FEATURE_RX_MSP`` (bit 14 of the feature mask) selects MSP as the receiver.
  Up to 4.4 the CLI names it (``feature RX_MSP``). In 4.5 and later the bit still exists
  but the CLI has no name for it: 4.6.0's ``featureNames`` in ``cli/cli.c`` lists
  RX_PPM, RX_SERIAL, RX_PARALLEL_PWM and RX_SPI only, and ``feature RX_MSP`` is rejected
  with ``###ERROR IN feature: INVALID NAME: RX_MSP###`` (measured against 4.6.0 SITL,
  docs/betaflight-sitl.md). There MSP is chosen in the Configurator's Receiver tab
  (Receiver mode "MSP", sent as ``MSP_SET_FEATURE_CONFIG``); with no receiver feature
  set, ``validateAndFixConfig`` falls back to the board's ``DEFAULT_RX_FEATURE``
  (RX_MSP on SITL, usually RX_SERIAL on real boards), so turning the others off is not
  enough. For 4.5+ the lines therefore say so in comments and set no feature.
  Lines starting with ``#`` are comments.
"""
from __future__ import annotations

import math

from quadadrc.runtime.labconfig import LabConfig

__all__ = ["betaflight_cli_lines", "PERMANENT_ID_ARM", "PERMANENT_ID_ANGLE", "PERMANENT_ID_MSP_OVERRIDE",
           "serial_update_rate_hz", "override_channels_mask", "rx_msp_feature_lines"]

PERMANENT_ID_ARM = 0
PERMANENT_ID_ANGLE = 1
PERMANENT_ID_MSP_OVERRIDE = 50
_SERIAL_RATE_MIN, _SERIAL_RATE_MAX = 500, 2000


def serial_update_rate_hz(loop_hz: float) -> int:
    """``serial_update_rate_hz`` for a setpoint stream at ``loop_hz``: at least 500 and
    2.5 × loop_hz (replies and telemetry share the task), rounded up to 100, at most 2000."""
    want = max(_SERIAL_RATE_MIN, 2.5 * loop_hz)
    return int(min(_SERIAL_RATE_MAX, math.ceil(want / 100.0) * 100))


def override_channels_mask(cfg: LabConfig) -> int:
    """Channels MSP overrides in ``msp_override`` mode: roll, pitch, throttle, yaw (bits
    0–3) and, with ``aux.override_angle``, the ANGLE channel; never ARM or the switch."""
    mask = 0b1111
    if cfg.aux.override_angle:
        mask |= 1 << (3 + cfg.aux.angle)
    return mask


def rx_msp_feature_lines(version: str) -> list[str]:
    """Lines that make MSP the receiver on Betaflight ``version`` (see the module notes)."""
    if version in ("4.3", "4.4"):
        return ["# receiver: MSP (turn off any other receiver feature, e.g. `feature -RX_SERIAL`)",
                "feature RX_MSP"]
    return [f"# receiver: MSP. Betaflight {version} has no CLI name for it (`feature RX_MSP` is rejected):",
            "# choose Receiver mode 'MSP' in the Configurator's Receiver tab (SITL uses MSP by default)"]


def _aux(slot: int, pid: int, aux_number: int, lo: int, hi: int) -> str:
    return f"aux {slot} {pid} {aux_number - 1} {lo} {hi} 0 0"


def betaflight_cli_lines(cfg: LabConfig) -> list[str]:
    """The CLI lines for ``cfg``, comments included, ending with ``save``.

    Parameters
    ----------
    cfg : LabConfig

    Returns
    -------
    list of str
    """
    sm, aux = cfg.stick_map, cfg.aux
    lo, hi = aux.range_us
    version = cfg.fc.betaflight_version
    lines = [f"# quadadrc: Betaflight {version} setup for {cfg.name} ({cfg.mode}, {cfg.rates.loop_hz:g} Hz)",
             "# assumes the default channel map AETR1234 (check with `map`)"]
    if cfg.mode == "rx_msp":
        lines += [*rx_msp_feature_lines(version),
                  _aux(0, PERMANENT_ID_ARM, aux.arm, lo, hi),
                  _aux(1, PERMANENT_ID_ANGLE, aux.angle, lo, hi)]
    else:
        mask = override_channels_mask(cfg)
        lines += ["# MSP override: needs firmware built with USE_RX_MSP_OVERRIDE; the pilot's radio",
                  f"# arms (AUX{aux.arm}) and holds MSP OVERRIDE (AUX{aux.override}); MSP drives channels mask {mask:#x}",
                  f"set msp_override_channels_mask = {mask}",
                  _aux(0, PERMANENT_ID_ARM, aux.arm, lo, hi),
                  _aux(1, PERMANENT_ID_ANGLE, aux.angle, lo, hi),
                  _aux(2, PERMANENT_ID_MSP_OVERRIDE, aux.override, lo, hi)]
    rate = serial_update_rate_hz(cfg.rates.loop_hz)
    lines += [f"# one MSP command per serial task run: {cfg.rates.loop_hz:g} Hz setpoints need >= 500",
              f"set serial_update_rate_hz = {rate}"]
    linear = sm.rates_type == "actual" and all(
        getattr(sm.rates, a).rc_rate == getattr(sm.rates, a).super_rate and getattr(sm.rates, a).expo == 0
        for a in ("roll", "pitch", "yaw"))
    lines += [f"# rates as in the stick map{' (linear)' if linear else ''}",
              f"set rates_type = {sm.rates_type.upper()}"]
    for axis in ("roll", "pitch", "yaw"):
        c = getattr(sm.rates, axis)
        lines += [f"set {axis}_rc_rate = {c.rc_rate}", f"set {axis}_srate = {c.super_rate}",
                  f"set {axis}_expo = {c.expo}"]
    for axis, lim in zip(("roll", "pitch", "yaw"), sm.rate_limit_dps):
        lines.append(f"set {axis}_rate_limit = {int(round(lim))}")
    lines += [f"set deadband = {int(round(sm.deadband_us))}", f"set yaw_deadband = {int(round(sm.yaw_deadband_us))}"]
    name = "angle_limit" if version in ("4.5", "4.6") else "level_angle_limit"
    lines += [f"set {name} = {int(round(sm.angle_limit_deg))}", "save"]
    return lines
