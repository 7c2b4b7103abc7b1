"""The channels a flight or a simulation run is shown on in Foxglove, one definition for
the MCAP export and the live server.

Every row (a flight-log record, or a simulation row renamed to flight-log names through
:data:`quadadrc.runtime.flightlog.SIM_COLUMNS`) becomes, at its own time ``t_s``:

========================  =======================  =============================================
topic                     schema                   content
========================  =======================  =============================================
``/tf``                   foxglove.FrameTransforms ``world`` → ``base_link`` (the drone), ``world``
                                                   → ``reference``
``/drone/pose``           foxglove.PoseInFrame     measured pose in ``world`` (z up, body FLU)
``/reference/pose``       foxglove.PoseInFrame     reference position and yaw ψ*
``/reference/path``       foxglove.PosesInFrame    the reference path (export: once, whole)
``/scene``                foxglove.SceneUpdate     the drone's body, the fan's cone (if any)
``/setpoint``             JSON                     roll/pitch/yaw-rate/thrust sent, u_x…u_z
``/estimate``             JSON                     observer position and velocity
``/disturbance``          JSON                     observer lumped disturbances ξ̂
``/rc``                   JSON                     MSP_SET_RAW_RC channels (µs)
``/timing``               JSON                     period, period error, lateness, latency, compute
``/state``                JSON                     safety state, arm, pose verdict, fault count
``/wind``                 JSON                     the wind at the drone (rigid-body runs)
``/log``                  foxglove.Log             transitions with their reasons, faults, notes
========================  =======================  =============================================

JSON fields carry their unit in the name (``thrust_n``, ``period_error_s``); a value that is
not finite is ``null``; a message whose values are all non-finite is not written. Poses
use ZYX Euler angles → quaternion through :func:`quadadrc.runtime.pose.euler_to_quat`.
"""
from __future__ import annotations

import json
import math
from typing import Any, Mapping, Sequence

from quadadrc.runtime.flightlog import SIM_COLUMNS

__all__ = ["GROUPS", "WORLD", "BODY", "REFERENCE", "Publisher", "require_sdk", "log_time_ns",
           "flight_names", "SDK_MISSING"]

WORLD, BODY, REFERENCE = "world", "base_link", "reference"

SDK_MISSING = ("the Foxglove export and live view need the optional extra: "
               "pip install 'quadadrc[foxglove]' (foxglove-sdk, mcap)")


def require_sdk():
    """The ``foxglove`` module, or ImportError with one line naming the extra to install."""
    try:
        import foxglove
        import foxglove.messages  # noqa: F401
    except ImportError:
        raise ImportError(SDK_MISSING) from None
    return foxglove


def _rc(i: int) -> str:
    return ("roll", "pitch", "throttle", "yaw")[i] if i < 4 else f"aux{i - 3}"


#: Plottable JSON channels: topic → ((field with unit, flight-log column), …).
GROUPS: dict[str, tuple[tuple[str, str], ...]] = {
    "/setpoint": (("roll_rad", "setpoint_roll_rad"), ("pitch_rad", "setpoint_pitch_rad"),
                  ("yaw_rate_rad_s", "setpoint_yaw_rate_radps"), ("thrust_n", "setpoint_thrust_n"),
                  ("u_x_mps2", "u_x_mps2"), ("u_y_mps2", "u_y_mps2"), ("u_z_mps2", "u_z_mps2")),
    "/estimate": (("x_m", "est_x_m"), ("y_m", "est_y_m"), ("z_m", "est_z_m"),
                  ("vx_mps", "est_vx_mps"), ("vy_mps", "est_vy_mps"), ("vz_mps", "est_vz_mps")),
    "/disturbance": (("xi_x_mps2", "est_xi_x_mps2"), ("xi_y_mps2", "est_xi_y_mps2"),
                     ("xi_z_mps2", "est_xi_z_mps2")),
    "/rc": tuple((f"{_rc(i)}_us", f"rc_us_{i}") for i in range(8)),
    "/timing": (("period_s", "period_s"), ("period_error_s", "period_error_s"), ("lateness_s", "lateness_s"),
                ("latency_s", "latency_s"), ("compute_s", "compute_s")),
    "/state": (("state_code", "state_code"), ("arm", "arm"), ("use_controller", "use_controller"),
               ("pose_status", "pose_status"), ("fault_count", "fault_count"), ("fc_armed", "fc_armed")),
    "/wind": (("wind_x_mps", "wind_x_mps"), ("wind_y_mps", "wind_y_mps"), ("wind_z_mps", "wind_z_mps")),
}

POSE = ("pose_x_m", "pose_y_m", "pose_z_m", "pose_psi_rad", "pose_theta_rad", "pose_phi_rad")
REF = ("ref_x_m", "ref_y_m", "ref_z_m", "ref_psi_rad")

#: Simulator columns of the rigid-body runs that are not in SIM_COLUMNS → flight-log names.
_FLIGHT_SIM_EXTRA = {"rc_roll_sent_us": "rc_us_0", "rc_pitch_sent_us": "rc_us_1", "rc_throttle_sent_us": "rc_us_2",
                     "rc_yaw_sent_us": "rc_us_3", "yaw_rate_cmd_radps": "setpoint_yaw_rate_radps"}


def flight_names(columns: Sequence[str]) -> dict[str, str]:
    """Simulator column → flight-log name, for the columns that have one (others keep theirs)."""
    inverse = {sim: flight for flight, sim in SIM_COLUMNS.items()}
    inverse.update(_FLIGHT_SIM_EXTRA)
    return {c: inverse.get(c, c) for c in columns}


def log_time_ns(t_s: float) -> int | None:
    """A row's time in nanoseconds (None: not finite or negative)."""
    if not math.isfinite(t_s) or t_s < 0:
        return None
    return int(round(t_s * 1e9))


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _json_schema(topic: str, fields: Sequence[str]) -> dict:
    return {"title": f"quadadrc{topic.replace('/', '.')}", "type": "object",
            "properties": {"t_s": {"type": "number"}, **{f: {"type": ["number", "null"]} for f in fields},
                           **({"state": {"type": "string"}} if topic == "/state" else {})}}


class Publisher:
    """The channels of one flight or run on a Foxglove context, and the messages of a row.

    Parameters
    ----------
    context : foxglove.Context
        Where the channels live (an MCAP writer or a WebSocket server is attached to it).
    columns : sequence of str
        The flight-log names the rows will hold; a JSON channel is created only when at
        least one of its columns is among them.
    prefix : str
        Topic and frame prefix (``"/adrc"``) when several runs share one file.
    """

    def __init__(self, context: Any, columns: Sequence[str], prefix: str = ""):
        fg = require_sdk()
        from foxglove import channels as ch
        from foxglove import messages as m

        self.m = m
        self.prefix = prefix.rstrip("/")
        pre = self.prefix
        frame = (lambda f: f"{pre.strip('/')}/{f}" if pre else f)
        self.world, self.body, self.reference = WORLD, frame(BODY), frame(REFERENCE)
        cols = set(columns)
        self.has_pose = all(c in cols for c in POSE)
        self.has_ref = all(c in cols for c in REF)
        self.counts: dict[str, int] = {}
        self.tf = ch.FrameTransformsChannel(f"{pre}/tf", context=context)
        self.pose = ch.PoseInFrameChannel(f"{pre}/drone/pose", context=context) if self.has_pose else None
        self.ref_pose = ch.PoseInFrameChannel(f"{pre}/reference/pose", context=context) if self.has_ref else None
        self.ref_path = ch.PosesInFrameChannel(f"{pre}/reference/path", context=context) if self.has_ref else None
        self.scene = ch.SceneUpdateChannel(f"{pre}/scene", context=context)
        self.log = ch.LogChannel(f"{pre}/log", context=context)
        self.groups: list[tuple[str, Any, tuple[tuple[str, str], ...]]] = []
        for topic, fields in GROUPS.items():
            present = tuple((f, c) for f, c in fields if c in cols)
            if present:
                schema = _json_schema(topic, [f for f, _ in present])
                self.groups.append((f"{pre}{topic}", fg.Channel(f"{pre}{topic}", schema=schema, context=context),
                                    present))
        self._states = None

    # ------------------------------------------------------------------ messages

    def _count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _ts(self, t_ns: int) -> Any:
        return self.m.Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)

    def _pose(self, x: float, y: float, z: float, eta: Sequence[float]) -> tuple[Any, Any, Any]:
        """(Pose, translation, rotation) of a position and ZYX Euler angles (ψ, θ, φ)."""
        from quadadrc.runtime.pose import euler_to_quat

        w, qx, qy, qz = euler_to_quat(eta)
        m = self.m
        v, q = m.Vector3(x=x, y=y, z=z), m.Quaternion(x=qx, y=qy, z=qz, w=w)
        return m.Pose(position=v, orientation=q), v, q

    def row(self, t_s: float, value: Mapping[str, float]) -> int:
        """Publish one row (flight-log names → values) at ``t_s``; returns messages written."""
        t_ns = log_time_ns(t_s)
        if t_ns is None:
            return 0
        m, ts, n = self.m, self._ts(t_ns), 0
        transforms = []
        if self.has_pose:
            p = [value[c] for c in POSE]
            if all(math.isfinite(v) for v in p):
                pose, v, q = self._pose(p[0], p[1], p[2], p[3:])
                transforms.append(m.FrameTransform(timestamp=ts, parent_frame_id=self.world,
                                                   child_frame_id=self.body, translation=v, rotation=q))
                self.pose.log(m.PoseInFrame(timestamp=ts, frame_id=self.world, pose=pose), log_time=t_ns)
                self._count(self.pose.topic())
                n += 1
        if self.has_ref:
            r = [value[c] for c in REF]
            if all(math.isfinite(v) for v in r):
                pose, v, q = self._pose(r[0], r[1], r[2], (r[3], 0.0, 0.0))
                transforms.append(m.FrameTransform(timestamp=ts, parent_frame_id=self.world,
                                                   child_frame_id=self.reference, translation=v, rotation=q))
                self.ref_pose.log(m.PoseInFrame(timestamp=ts, frame_id=self.world, pose=pose), log_time=t_ns)
                self._count(self.ref_pose.topic())
                n += 1
        if transforms:
            self.tf.log(m.FrameTransforms(transforms=transforms), log_time=t_ns)
            self._count(self.tf.topic())
            n += 1
        for topic, channel, fields in self.groups:
            msg = {f: _finite(float(value[c])) for f, c in fields}
            if all(v is None for v in msg.values()):
                continue
            msg["t_s"] = t_s
            if topic.endswith("/state") and msg.get("state_code") is not None:
                msg["state"] = self._state_name(msg["state_code"])
            channel.log(json.dumps(msg, allow_nan=False).encode(), log_time=t_ns)
            self._count(topic)
            n += 1
        return n

    def _state_name(self, code: float) -> str:
        from quadadrc.runtime.safety import state_from_code

        state = state_from_code(code)
        return state.value if state is not None else ""

    def path(self, t_s: float, points: Sequence[Sequence[float]]) -> None:
        """The reference path: (x, y, z, ψ) points, as one PosesInFrame at ``t_s``."""
        t_ns = log_time_ns(t_s)
        if self.ref_path is None or t_ns is None or not points:
            return
        self.path_poses(t_s, [self.ref_pose_of(p) for p in points])

    def ref_pose_of(self, point: Sequence[float]) -> Any:
        """The ``foxglove.Pose`` of a reference point (x, y, z, ψ)."""
        x, y, z, psi = point
        return self._pose(x, y, z, (psi, 0.0, 0.0))[0]

    def path_poses(self, t_s: float, poses: Sequence[Any]) -> None:
        """The reference path from poses made by :meth:`ref_pose_of`."""
        t_ns = log_time_ns(t_s)
        if self.ref_path is None or t_ns is None or not poses:
            return
        self.ref_path.log(self.m.PosesInFrame(timestamp=self._ts(t_ns), frame_id=self.world, poses=poses),
                          log_time=t_ns)
        self._count(self.ref_path.topic())

    def scene_update(self, t_s: float, fan: Mapping[str, Any] | None = None, arm_m: float = 0.17) -> None:
        """The drone's body (a flat box with a red arrow along body x, fixed to ``base_link``)
        and, when ``fan`` is given (a scenario's ``[wind.fan]``), its cone in ``world``."""
        t_ns = log_time_ns(t_s)
        if t_ns is None:
            return
        m, ts = self.m, self._ts(t_ns)
        origin = m.Pose(position=m.Vector3(x=0, y=0, z=0), orientation=m.Quaternion(x=0, y=0, z=0, w=1))
        body = m.SceneEntity(
            timestamp=ts, frame_id=self.body, id="drone", frame_locked=True,
            cubes=[m.CubePrimitive(pose=origin, size=m.Vector3(x=2 * arm_m, y=2 * arm_m, z=0.04),
                                   color=m.Color(r=0.2, g=0.4, b=0.9, a=0.8))],
            arrows=[m.ArrowPrimitive(pose=origin, shaft_length=arm_m * 1.5, shaft_diameter=0.015,
                                     head_length=0.05, head_diameter=0.04, color=m.Color(r=0.9, g=0.1, b=0.1, a=1))])
        entities = [body]
        cone = self._fan_cone(ts, fan) if fan else None
        if cone is not None:
            entities.append(cone)
        self.scene.log(m.SceneUpdate(entities=entities), log_time=t_ns)
        self._count(self.scene.topic())

    def _fan_cone(self, ts: Any, fan: Mapping[str, Any]) -> Any:
        """A truncated cone from the fan along its axis to the table's last distance."""
        if not fan.get("enabled", False):
            return None
        try:
            pos = [float(v) for v in fan["position_m"]]
            axis = [float(v) for v in fan["axis"]]
            cone = fan.get("cone") or {}
            r_ref, d_ref = float(cone.get("radius_m", 0.5)), float(cone.get("ref_distance_m", 1.0))
            spread = float(cone.get("spread", 0.0))
            length = max(float(d) for d in fan["table"]["distance_m"]) + float(fan.get("taper_m", 0.0))
        except (KeyError, TypeError, ValueError):
            return None
        norm = math.sqrt(sum(a * a for a in axis))
        if not norm > 0 or not length > 0:
            return None
        ax = [a / norm for a in axis]
        radius = lambda d: max(r_ref + spread * (d - d_ref), 0.01)  # noqa: E731
        # the cylinder's own axis is +z: q = (1 + z·a, z × a) normalised, z × a = (-a_y, a_x, 0)
        if ax[2] < -1.0 + 1e-9:
            w, qx, qy, qz = 0.0, 1.0, 0.0, 0.0
        else:
            s = math.sqrt(2.0 * (1.0 + ax[2]))
            w, qx, qy, qz = s / 2.0, -ax[1] / s, ax[0] / s, 0.0
        m = self.m
        centre = m.Vector3(x=pos[0] + ax[0] * length / 2, y=pos[1] + ax[1] * length / 2, z=pos[2] + ax[2] * length / 2)
        big = 2 * radius(length)
        return m.SceneEntity(
            timestamp=ts, frame_id=self.world, id="fan_cone",
            cylinders=[m.CylinderPrimitive(
                pose=m.Pose(position=centre, orientation=m.Quaternion(x=qx, y=qy, z=qz, w=w)),
                size=m.Vector3(x=big, y=big, z=length), bottom_scale=radius(0.0) / radius(length), top_scale=1.0,
                color=m.Color(r=0.3, g=0.8, b=1.0, a=0.15))])

    def event(self, t_s: float, kind: str, message: str, data: Mapping[str, Any] | None = None) -> bool:
        """One log event (transition, fault, note, end …) as a ``foxglove.Log`` message."""
        t_ns = log_time_ns(t_s)
        if t_ns is None:
            return False
        m = self.m
        data = data or {}
        if kind == "transition" and "to_state" in data:
            text = f"{data.get('from_state', '?')} → {data['to_state']}: {message}"
            bad = data["to_state"] in ("hold", "descend", "killed")
            level = m.LogLevel.Warning if bad else m.LogLevel.Info
        else:
            text = f"{kind}: {message}"
            level = {"fault": m.LogLevel.Error, "error": m.LogLevel.Error}.get(kind, m.LogLevel.Info)
        self.log.log(m.Log(timestamp=self._ts(t_ns), level=level, message=text, name=f"quadadrc.{kind}"),
                     log_time=t_ns)
        self._count(self.log.topic())
        return True

    def close(self) -> None:
        """Close every channel (unadvertised on a live server)."""
        for channel in (self.tf, self.pose, self.ref_pose, self.ref_path, self.scene, self.log,
                        *(c for _, c, _ in self.groups)):
            if channel is not None:
                channel.close()
