"""Golden Betaflight CLI lines for the example LAB files and the options that change them.

Facts behind the lines (Betaflight source, see quadadrc.runtime.betaflight_cli): aux
<slot> <permanentId> <auxIndex> <start> <end> <logic> <linkedTo>; ARM = 0, ANGLE = 1,
MSP OVERRIDE = 50; angle_limit (4.5+) vs level_angle_limit (4.3/4.4)."""
from __future__ import annotations

from pathlib import Path

import pytest

from quadadrc.runtime.betaflight_cli import (PERMANENT_ID_ANGLE, PERMANENT_ID_ARM, PERMANENT_ID_MSP_OVERRIDE,
                                             betaflight_cli_lines, override_channels_mask, serial_update_rate_hz)
from quadadrc.runtime.labconfig import load_lab_config

ROOT = Path(__file__).resolve().parents[1]
RATES = [
    "# rates as in the stick map (linear)",
    "set rates_type = ACTUAL",
    "set roll_rc_rate = 67", "set roll_srate = 67", "set roll_expo = 0",
    "set pitch_rc_rate = 67", "set pitch_srate = 67", "set pitch_expo = 0",
    "set yaw_rc_rate = 67", "set yaw_srate = 67", "set yaw_expo = 0",
    "set roll_rate_limit = 1998", "set pitch_rate_limit = 1998", "set yaw_rate_limit = 1998",
    "set deadband = 0", "set yaw_deadband = 0",
]

GOLDEN_PAPER = [
    "# quadadrc: Betaflight 4.5 setup for lab-paper (msp_override, 200 Hz)",
    "# assumes the default channel map AETR1234 (check with `map`)",
    "# MSP override: needs firmware built with USE_RX_MSP_OVERRIDE; the pilot's radio",
    "# arms (AUX1) and holds MSP OVERRIDE (AUX3); MSP drives channels mask 0x2f",
    "set msp_override_channels_mask = 47",
    "aux 0 0 0 1700 2100 0 0",
    "aux 1 1 1 1700 2100 0 0",
    "aux 2 50 2 1700 2100 0 0",
    "# one MSP command per serial task run: 200 Hz setpoints need >= 500",
    "set serial_update_rate_hz = 500",
    *RATES,
    "set angle_limit = 60",
    "save",
]

GOLDEN_SITL = [
    "# quadadrc: Betaflight 4.6 setup for lab-sitl (rx_msp, 200 Hz)",
    "# assumes the default channel map AETR1234 (check with `map`)",
    # 4.6 has no CLI name for the MSP receiver: `feature RX_MSP` is rejected (measured on SITL)
    "# receiver: MSP. Betaflight 4.6 has no CLI name for it (`feature RX_MSP` is rejected):",
    "# choose Receiver mode 'MSP' in the Configurator's Receiver tab (SITL uses MSP by default)",
    "aux 0 0 0 1700 2100 0 0",
    "aux 1 1 1 1700 2100 0 0",
    "# one MSP command per serial task run: 200 Hz setpoints need >= 500",
    "set serial_update_rate_hz = 500",
    *RATES,
    "set angle_limit = 60",
    "save",
]


def test_golden_paper():
    assert betaflight_cli_lines(load_lab_config(ROOT / "examples" / "lab-paper.toml")) == GOLDEN_PAPER


def test_golden_sitl():
    assert betaflight_cli_lines(load_lab_config(ROOT / "examples" / "lab-sitl.toml")) == GOLDEN_SITL


@pytest.mark.parametrize("version, feature", [("4.3", True), ("4.4", True), ("4.5", False), ("4.6", False)])
def test_rx_msp_feature_line_per_version(version, feature):
    cfg = load_lab_config(ROOT / "examples" / "lab-sitl.toml", [f'fc.betaflight_version="{version}"'])
    lines = betaflight_cli_lines(cfg)
    assert ("feature RX_MSP" in lines) is feature
    assert not any(ln.startswith("feature") for ln in lines if ln != "feature RX_MSP")
    assert "set angle_limit = 60" in lines or "set level_angle_limit = 60" in lines


def test_box_ids_from_betaflight():
    assert (PERMANENT_ID_ARM, PERMANENT_ID_ANGLE, PERMANENT_ID_MSP_OVERRIDE) == (0, 1, 50)


def test_other_channels_rates_and_old_firmware():
    cfg = load_lab_config(ROOT / "examples" / "lab-sitl.toml", [
        "aux.arm=4", "aux.angle=6", "aux.range_us=[1800, 2100]", 'fc.betaflight_version="4.4"',
        'stick_map.rates_type="betaflight"', "stick_map.rates.roll={rc_rate=100, super_rate=0, expo=0}",
        "stick_map.angle_limit_deg=55", "rates.loop_hz=400", "stick_map.deadband_us=5"])
    lines = betaflight_cli_lines(cfg)
    assert "aux 0 0 3 1800 2100 0 0" in lines and "aux 1 1 5 1800 2100 0 0" in lines
    assert "set serial_update_rate_hz = 1000" in lines
    assert "# rates as in the stick map" in lines and "set rates_type = BETAFLIGHT" in lines
    assert "set roll_rc_rate = 100" in lines and "set roll_srate = 0" in lines
    assert "set level_angle_limit = 55" in lines and not any(l.startswith("set angle_limit") for l in lines)
    assert "set deadband = 5" in lines and lines[-1] == "save"


def test_override_mask_without_angle():
    cfg = load_lab_config(ROOT / "examples" / "lab-paper.toml", ["aux.override_angle=false"])
    assert override_channels_mask(cfg) == 15
    assert "set msp_override_channels_mask = 15" in betaflight_cli_lines(cfg)


@pytest.mark.parametrize("hz, rate", [(50, 500), (200, 500), (250, 700), (400, 1000), (1000, 2000), (2000, 2000)])
def test_serial_update_rate(hz, rate):
    assert serial_update_rate_hz(hz) == rate
