"""`quadadrc export --to mcap`: read the file back with the mcap reader (and the protobuf
decoder for Foxglove's well-known schemas) and check it against the source log or run."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

from quadadrc.cli import main  # noqa: E402
from quadadrc.runtime.flightlog import read_flight_log  # noqa: E402
from quadadrc.runtime.pose import euler_to_quat  # noqa: E402
from quadadrc.runtime.safety import state_from_code  # noqa: E402
from test_runtime_loop import fly_virtual  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
POSE = ["pose_x_m", "pose_y_m", "pose_z_m", "pose_psi_rad", "pose_theta_rad", "pose_phi_rad"]
REF = ["ref_x_m", "ref_y_m", "ref_z_m", "ref_psi_rad"]


def read_mcap(path):
    """(summary, {topic: [(log_time, decoded or JSON dict)]}, metadata {name: dict})."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            else:
                value = DecoderFactory().decoder_for(channel.message_encoding, schema)(message.data)
            msgs.setdefault(channel.topic, []).append((message.log_time, value))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, msgs, meta


def ns(t):
    return int(round(t * 1e9))


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("flight")
    loop, fc, result = fly_virtual(d, 2.0)
    return d / "flight.qalog"


def test_flight_log_round_trip_channels_schemas_counts_times_and_values(flight, tmp_path, capsys):
    out = tmp_path / "f.mcap"
    assert main(["export", str(flight), "--to", "mcap", "--out", str(out)]) == 0
    header, rec, events = read_flight_log(flight)
    summary, msgs, meta = read_mcap(out)
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert schemas == {
        "/tf": "foxglove.FrameTransforms", "/drone/pose": "foxglove.PoseInFrame",
        "/reference/pose": "foxglove.PoseInFrame", "/reference/path": "foxglove.PosesInFrame",
        "/scene": "foxglove.SceneUpdate", "/log": "foxglove.Log",
        "/setpoint": "quadadrc.setpoint", "/estimate": "quadadrc.estimate", "/disturbance": "quadadrc.disturbance",
        "/rc": "quadadrc.rc", "/timing": "quadadrc.timing", "/state": "quadadrc.state"}
    pose_ok = np.all(np.isfinite(np.column_stack([rec[c] for c in POSE])), axis=1)
    ref_ok = np.all(np.isfinite(np.column_stack([rec[c] for c in REF])), axis=1)
    est_ok = np.isfinite(rec["est_x_m"])
    assert 0 < ref_ok.sum() < pose_ok.sum() < len(rec)       # before take-off: a pose but no reference
    counts = {t: len(v) for t, v in msgs.items()}
    assert counts == {"/drone/pose": pose_ok.sum(), "/reference/pose": ref_ok.sum(), "/tf": (pose_ok | ref_ok).sum(),
                      "/setpoint": len(rec), "/rc": len(rec), "/timing": len(rec), "/state": len(rec),
                      "/estimate": est_ok.sum(), "/disturbance": est_ok.sum(), "/reference/path": 1, "/scene": 1,
                      "/log": len(events)}
    assert summary.statistics.message_start_time == ns(rec["t_s"][0])
    assert summary.statistics.message_end_time == max(ns(rec["t_s"][-1]), ns(events[-1]["t_s"]))
    # the drone's pose, sample by sample
    poses = msgs["/drone/pose"]
    rows = rec[pose_ok]
    assert [t for t, _ in poses] == [ns(t) for t in rows["t_s"]]
    for k in (0, len(rows) // 2, len(rows) - 1):
        p = poses[k][1].pose
        assert (p.position.x, p.position.y, p.position.z) == pytest.approx(
            (rows["pose_x_m"][k], rows["pose_y_m"][k], rows["pose_z_m"][k]), abs=1e-12)
        w, x, y, z = euler_to_quat([rows[c][k] for c in POSE[3:]])
        assert (p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z) == pytest.approx((w, x, y, z))
        assert poses[k][1].frame_id == "world"
    tf = msgs["/tf"][len(msgs["/tf"]) // 2][1].transforms
    assert {t.child_frame_id for t in tf} == {"base_link", "reference"} and {t.parent_frame_id for t in tf} == {"world"}
    # JSON channels: units in the field names, values equal to the log's
    mid = len(rec) // 2
    sp = msgs["/setpoint"][mid][1]
    assert sp["thrust_n"] == rec["setpoint_thrust_n"][mid] and sp["roll_rad"] == rec["setpoint_roll_rad"][mid]
    assert sp["t_s"] == rec["t_s"][mid]
    rc = msgs["/rc"][mid][1]
    assert [rc[k] for k in ("roll_us", "pitch_us", "throttle_us", "yaw_us")] == [rec[f"rc_us_{i}"][mid] for i in range(4)]
    timing = msgs["/timing"][mid][1]
    assert timing["period_error_s"] == rec["period_error_s"][mid] and timing["compute_s"] == rec["compute_s"][mid]
    states = [m["state"] for _, m in msgs["/state"]]
    assert states == [state_from_code(c).value for c in rec["state_code"]] and "flying" in states
    dist = msgs["/disturbance"][-1][1]
    last_est = rec[est_ok][-1]
    assert dist["xi_z_mps2"] == last_est["est_xi_z_mps2"]
    # safety transitions as log messages with their reasons, at their own times
    logs = msgs["/log"]
    transitions = [e for e in events if e["kind"] == "transition"]
    texts = [m.message for _, m in logs]
    for e in transitions:
        assert f"{e['from_state']} → {e['to_state']}: {e['message']}" in texts
    assert [t for t, _ in logs] == [ns(e["t_s"]) for e in events]
    assert json.loads(meta["quadadrc.export"]["problems"]) == [] and meta["quadadrc.export"]["complete"] == "true"
    assert "base_link" in {e.frame_id for e in msgs["/scene"][0][1].entities}


def test_damaged_and_truncated_log_exports_what_is_valid_and_says_what_was_not(flight, tmp_path, capsys):
    data = bytearray(flight.read_bytes())
    bad = tmp_path / "bad.qalog"
    mid = len(data) // 2
    data[mid:mid + 16] = b"\xff" * 16          # one chunk fails its CRC
    bad.write_bytes(bytes(data[:len(data) - 700]))   # and the tail is cut
    header, rec, events = read_flight_log(bad)
    assert header["reader"]["problems"] and 0 < len(rec) < len(read_flight_log(flight).records)
    out = tmp_path / "bad.mcap"
    assert main(["export", str(bad), "--out", str(out)]) == 4
    err = capsys.readouterr().err
    assert "CRC" in err and "truncat" in err.lower()
    summary, msgs, meta = read_mcap(out)
    assert len(msgs["/setpoint"]) == len(rec) and len(msgs["/log"]) == len(events)
    assert [m["t_s"] for _, m in msgs["/timing"]] == list(rec["t_s"])
    problems = json.loads(meta["quadadrc.export"]["problems"])
    assert len(problems) == len(header["reader"]["problems"]) and meta["quadadrc.export"]["complete"] == "false"


def test_unreadable_log_or_unusable_output_writes_nothing(flight, tmp_path, capsys):
    junk = tmp_path / "junk.qalog"
    junk.write_bytes(b"not a flight log")
    assert main(["export", str(junk), "--out", str(tmp_path / "j.mcap")]) == 2
    assert "not a quadadrc flight log" in capsys.readouterr().err and not (tmp_path / "j.mcap").exists()
    out = tmp_path / "x.mcap"
    out.write_bytes(b"keep")
    assert main(["export", str(flight), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"keep"
    assert main(["export", str(flight), "--out", str(flight), "--force"]) == 2
    assert "is the input" in capsys.readouterr().err
    assert main(["export", str(flight), "--out", str(out), "--force", "-q"]) == 0
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []   # no temporary left


def test_missing_extra_is_one_line_naming_it(flight, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)
    assert main(["export", str(flight), "--out", str(tmp_path / "m.mcap")]) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install 'quadadrc[foxglove]'" in err and len(err.splitlines()) == 1


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim") / "paper"
    assert main(["simulate", str(ROOT / "scenarios/paper-sim.toml"), "--controller", "all", "--set", "run.duration_s=1",
                 "--set", "run.transient_s=0.5",
                 "--out", str(d), "--quiet"]) == 0
    return d


def test_paper_model_run_set_round_trip_under_one_prefix_per_run(paper_runs, tmp_path):
    from quadadrc.outputs import read_timeseries

    out = tmp_path / "p.mcap"
    assert main(["export", str(paper_runs), "--out", str(out), "-q"]) == 0
    summary, msgs, meta = read_mcap(out)
    runs = sorted(p.name for p in paper_runs.iterdir() if (p / "summary.json").is_file())
    assert runs == ["adrc", "ct", "pid"]
    for run in runs:
        ts = read_timeseries(paper_runs / run)
        n = len(ts["t_s"])
        assert len(msgs[f"/{run}/drone/pose"]) == n == len(msgs[f"/{run}/setpoint"]) == len(msgs[f"/{run}/tf"])
        assert f"/{run}/rc" not in msgs and f"/{run}/log" not in msgs      # a simulation has neither
        assert msgs[f"/{run}/drone/pose"][0][0] == 0 and msgs[f"/{run}/drone/pose"][-1][0] == ns(ts["t_s"][-1])
        k = n // 3
        p = msgs[f"/{run}/drone/pose"][k][1].pose.position
        assert (p.x, p.y, p.z) == pytest.approx((ts["x_m"][k], ts["y_m"][k], ts["z_m"][k]), abs=1e-12)
        assert msgs[f"/{run}/setpoint"][k][1]["thrust_n"] == ts["thrust_n"][k]
        observed = np.isfinite(ts["xi_x_hat_mps2"])
        assert observed.all() == (run == "adrc") and observed.any() == (run == "adrc")   # only ADRC observes
        if observed.all():
            assert msgs[f"/{run}/disturbance"][k][1]["xi_x_mps2"] == ts["xi_x_hat_mps2"][k]
            assert msgs[f"/{run}/estimate"][k][1]["z_m"] == ts["z_hat_m"][k]
        else:
            assert f"/{run}/disturbance" not in msgs and f"/{run}/estimate" not in msgs
        tf = msgs[f"/{run}/tf"][k][1].transforms
        assert {t.child_frame_id for t in tf} == {f"{run}/base_link", f"{run}/reference"}
        assert json.loads(meta[f"quadadrc.{run}"]["summary"])["controller"] == run
        path = msgs[f"/{run}/reference/path"][0][1].poses
        assert path[0].position.x == pytest.approx(ts["x_ref_m"][0])
    # --rate: at most one row per 1/rate of log time
    slow = tmp_path / "slow.mcap"
    assert main(["export", str(paper_runs / "adrc"), "--out", str(slow), "--rate", "100", "-q"]) == 0
    _, few, _ = read_mcap(slow)
    t = [m["t_s"] for _, m in few["/setpoint"]]
    assert len(t) == 101 and np.diff(t) == pytest.approx(np.full(100, 0.01), abs=1e-9)


def test_rigid_body_run_shows_the_fans_cone_only_with_wind(tmp_path):
    d = tmp_path / "fw"
    assert main(["simulate", str(ROOT / "scenarios/paper-flight-wind.toml"), "--set", "run.duration_s=0.5",
                 "--set", "run.transient_s=0.2",
                 "--out", str(d), "--quiet"]) == 0
    out = tmp_path / "fw.mcap"
    assert main(["export", str(d), "--out", str(out), "-q"]) == 0
    _, msgs, _ = read_mcap(out)
    ids = {run: {e.id for e in msgs[f"/{run}/scene"][0][1].entities} for run in ("wind", "no_wind")}
    assert ids == {"wind": {"drone", "fan_cone"}, "no_wind": {"drone"}}
    cone = next(e for e in msgs["/wind/scene"][0][1].entities if e.id == "fan_cone").cylinders[0]
    # the fan at x = -3 m blowing +x, its table to 5 m plus a 1 m taper: centred 3 m downstream
    assert (cone.pose.position.x, cone.pose.position.y, cone.pose.position.z) == pytest.approx((0.0, 0.0, 1.0))
    assert cone.size.z == pytest.approx(6.0)
    # the cylinder's +z turned onto +x
    q = cone.pose.orientation
    assert (q.w, q.x, q.y, q.z) == pytest.approx((math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0))
    wind = msgs["/wind/wind"]
    assert set(wind[0][1]) == {"t_s", "wind_x_mps", "wind_y_mps", "wind_z_mps"}
    assert len(msgs["/wind/rc"]) == len(wind) and "roll_us" in msgs["/wind/rc"][0][1]


def test_the_shipped_foxglove_layout_plots_only_fields_the_export_writes():
    from quadadrc.export.channels import GROUPS

    layout = json.loads((ROOT / "examples/foxglove-layout.json").read_text(encoding="utf-8"))
    fields = {topic: {f for f, _ in group} | {"t_s"} | ({"state"} if topic == "/state" else set())
              for topic, group in GROUPS.items()}
    pose_paths = {f"{t}.pose.position.{a}" for t in ("/drone/pose", "/reference/pose") for a in "xyz"}
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert len(paths) > 15
    for path in paths:
        topic, _, field = path.partition(".")
        assert path in pose_paths or field in fields.get(topic, ()), path
    panels = set(layout["configById"])

    def leaves(node):
        return {node} if isinstance(node, str) else leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == panels
    assert layout["configById"]["RosOut!log"]["topicToRender"] == "/log"
