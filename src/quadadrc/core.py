"""Typed Python access to the C core (``quadadrc._core``).

Every class here is a thin, typed shell over one C module; the maths lives in ``core/``
only. Core status codes become :class:`CoreError` with the core's own message.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from quadadrc._core import ffi, lib

__all__ = [
    "CoreError", "ConfigError", "check", "DISCRETIZATIONS", "gpio_gains_hurwitz",
    "gpio_gains_bandwidth", "is_hurwitz", "GPIO", "AdrcZ", "AdrcXY", "angle_references",
    "xy_accel_from_angles", "AttitudeAdrc", "ContinuousTwisting", "RobustExactDifferentiator",
    "Pid", "OuterLoop", "OuterOutput", "PaperPlant", "Reference", "smooth_step", "SIGNALS", "SimResult", "simulate",
    "simulate_batch", "run_stepper", "new_sim_config", "fill_struct", "struct_to_dict",
    "MEMORY_BUDGET_GIB", "MAX_STEPS", "BudgetError", "log_bytes", "check_budget",
]


class CoreError(RuntimeError):
    """A core function returned a non-zero status code.

    Attributes
    ----------
    code : int
        The ``qa_status`` code.
    where : str
        What was being done when the core refused.
    reason : str
        The core's message for ``code`` alone (for messages that name the user's field).
    """

    def __init__(self, code: int, where: str):
        self.code = int(code)
        self.where = where
        self.reason = ffi.string(lib.qa_status_message(self.code)).decode()
        super().__init__(f"{where}: {self.reason} (core status {self.code})")


class ConfigError(ValueError):
    """A configuration value cannot be given to the core (unknown field, wrong type)."""


def check(code: int, where: str) -> None:
    """Raise :class:`CoreError` unless ``code`` is ``QA_OK``.

    Parameters
    ----------
    code : int
        Status returned by a core function.
    where : str
        Description of the call, used in the message.
    """
    if code != lib.QA_OK:
        raise CoreError(code, where)


#: Standard gravity as the core writes it (QA_G, qa_types.h), m/s²: the one value the
#: Python side uses (configuration defaults, the library, the supervisor).
G_MPS2 = 9.81

DISCRETIZATIONS = {"euler": lib.QA_DISC_EULER, "rk4": lib.QA_DISC_RK4, "zoh": lib.QA_DISC_ZOH,
                   "sampled": lib.QA_DISC_SAMPLED}
INTEGRATORS = {"euler": lib.QA_INT_EULER, "rk4": lib.QA_INT_RK4}
#: qa_estimator_form and qa_observer_input of outer_loop.h
ESTIMATOR_FORMS = {"predictor": lib.QA_FORM_PREDICTOR, "current": lib.QA_FORM_CURRENT}
OBSERVER_INPUTS = {"commanded": lib.QA_OBS_INPUT_COMMANDED, "attitude": lib.QA_OBS_INPUT_ATTITUDE}


def outer_loop_fields(values: Mapping[str, Any], where: str = "outer_loop") -> dict:
    """``qa_outer_params`` fields with the enumerations given by name (observer_method,
    estimator_form, observer_input) turned into the core's numbers."""
    if not isinstance(values, Mapping):
        raise ConfigError(f"{where} must be a table of qa_outer_params fields, got {_short(values)}")
    p = dict(values)
    for key, table in (("observer_method", DISCRETIZATIONS), ("estimator_form", ESTIMATOR_FORMS),
                       ("observer_input", OBSERVER_INPUTS)):
        if isinstance(p.get(key), str):
            p[key] = _method(p[key], table, f"{where}.{key}")
    for key in ("pose_latency_s", "input_latency_s"):
        if isinstance(p.get(key), str):
            raise ConfigError(f"{where}.{key} = {p[key]!r}: only quadadrc fly resolves this (it measures the "
                              f"latency on the ground); give seconds here")
    return p


def _method(name: str | int, table: Mapping[str, int], what: str) -> int:
    if isinstance(name, (int, np.integer)):
        return int(name)
    try:
        return table[name.lower()]
    except (KeyError, AttributeError):
        raise ConfigError(f"{what} must be one of {sorted(table)}, got {name!r}") from None


def gpio_gains_hurwitz(r: int, zeta: float, wn: float, p: float | None = None) -> np.ndarray:
    """Observer gains by Hurwitz matching, eq. (10): (s + p)^r (s² + 2ζωn s + ωn²).

    Parameters
    ----------
    r : int
        Number of extended states (1, 2 or 3).
    zeta, wn : float
        Damping and natural frequency (rad/s) of the quadratic factor.
    p : float, optional
        Real pole (rad/s); ``None`` selects ``p = wn`` as the paper implies.

    Returns
    -------
    numpy.ndarray
        ``lambda[i]``, the coefficient of s^i, i = 0 … r + 1 (the paper's λ0, λ1, λ2).
    """
    out = ffi.new("qa_real[]", lib.QA_GPIO_MAX_N)
    check(lib.qa_gpio_gains_hurwitz(r, zeta, wn, 0.0 if p is None else p, out), "gpio_gains_hurwitz")
    return np.array([out[i] for i in range(r + 2)])


def gpio_gains_bandwidth(r: int, wo: float) -> np.ndarray:
    """All-pole observer gains (s + ωo)^(2 + r); same layout as :func:`gpio_gains_hurwitz`."""
    out = ffi.new("qa_real[]", lib.QA_GPIO_MAX_N)
    check(lib.qa_gpio_gains_bandwidth(r, wo, out), "gpio_gains_bandwidth")
    return np.array([out[i] for i in range(r + 2)])


def is_hurwitz(coeffs: Sequence[float]) -> bool:
    """Whether s^n + c[n-1] s^(n-1) + … + c[0] is Hurwitz (coefficients low to high)."""
    c = ffi.new("qa_real[]", [float(v) for v in coeffs])
    return lib.qa_poly_is_hurwitz(len(coeffs), c) == lib.QA_OK


class GPIO:
    """Generalized proportional integral observer of order r (eqs. 7–10).

    Parameters
    ----------
    lambdas : sequence of float
        Error polynomial coefficients, low to high (length r + 2).
    dt : float
        Sample time (s).
    method : {"euler", "rk4", "zoh", "sampled"}
        Discretization, computed once here. "euler", "rk4" and "zoh" discretize the
        continuous observer with the measurement held over the sample; "sampled" designs
        the observer on the exactly sampled plant (error poles at exp(s_i dt)), which
        removes the velocity-proportional bias of ξ̂ that a held measurement causes.

    Raises
    ------
    CoreError
        Non-Hurwitz or non-finite gains, bad dt, or a discretization unstable at dt.
    """

    def __init__(self, lambdas: Sequence[float], dt: float, method: str = "euler"):
        r = len(lambdas) - 2
        self._o = ffi.new("qa_gpio *")
        lam = ffi.new("qa_real[]", [float(v) for v in lambdas] + [0.0] * 3)
        check(lib.qa_gpio_init(self._o, r, lam, float(dt), _method(method, DISCRETIZATIONS, "method")),
              f"GPIO(r={r}, dt={dt}, method={method!r})")

    @property
    def r(self) -> int:
        """Number of extended states."""
        return int(self._o.r)

    @property
    def n(self) -> int:
        """Observer dimension, r + 2."""
        return int(self._o.n)

    @property
    def state(self) -> np.ndarray:
        """Current estimate (position, velocity, ξ̂, ξ̂', …)."""
        return np.array([self._o.x[i] for i in range(self.n)])

    @state.setter
    def state(self, x: Sequence[float]) -> None:
        if len(x) != self.n:
            raise ValueError(f"state must have {self.n} entries, got {len(x)}")
        lib.qa_gpio_set_state(self._o, ffi.new("qa_real[]", [float(v) for v in x]))

    @property
    def transition(self) -> np.ndarray:
        """Discrete error-transition matrix A_d (n × n)."""
        n, m = self.n, lib.QA_GPIO_MAX_N
        return np.array([[self._o.ad[i * m + j] for j in range(n)] for i in range(n)])

    @property
    def hold_bias_per_speed(self) -> float:
        """Steady bias of ξ̂ per unit speed (s⁻¹) tracking a constant-speed ramp without
        disturbance (``qa_gpio_hold_bias``): ≈ 0 for ``sampled`` and ``euler``; ``rk4`` and
        ``zoh`` hold the measurement over the step and are biased."""
        out = ffi.new("qa_real *")
        check(lib.qa_gpio_hold_bias(self._o, out), "GPIO hold bias")
        return float(out[0])

    @property
    def plant(self) -> tuple[np.ndarray, np.ndarray]:
        """(Φ, Γ): the plant the observer sees (the integrator chain with its input) exactly
        sampled at dt (``qa_gpio_plant``), what a prediction without measurement uses
        (``qa_gpio_predict``; the outer loop's Smith predictor) whatever the discretization."""
        n, m = self.n, lib.QA_GPIO_MAX_N
        phi, gam = ffi.new("qa_real[]", m * m), ffi.new("qa_real[]", m)
        lib.qa_gpio_plant(self._o, phi, gam)
        return (np.array([[phi[i * m + j] for j in range(n)] for i in range(n)]), np.array([gam[i] for i in range(n)]))

    def current(self, y: float) -> np.ndarray:
        """The current estimate x̂[k|k] for measurement ``y`` (``qa_gpio_current``), without
        advancing the observer."""
        out = ffi.new("qa_real[]", lib.QA_GPIO_MAX_N)
        lib.qa_gpio_current(self._o, float(y), out)
        return np.array([out[i] for i in range(self.n)])

    def step(self, y: float, u: float) -> np.ndarray:
        """Advance one sample with measurement ``y`` and applied input term ``u``."""
        lib.qa_gpio_step(self._o, float(y), float(u))
        return self.state


def _zparams(mass_kg, k0z, k1z, thrust_min_n, thrust_max_n, tilt_cos_min):
    p = ffi.new("qa_adrc_z_params *", dict(mass_kg=mass_kg, k0z=k0z, k1z=k1z, thrust_min_n=thrust_min_n,
                                           thrust_max_n=thrust_max_n, tilt_cos_min=tilt_cos_min))
    check(lib.qa_adrc_z_check(p), "AdrcZ parameters")
    return p


@dataclass(frozen=True)
class ZOutput:
    """Result of the z law: auxiliary input, applied thrust, observer input, saturation."""

    u_z: float
    thrust_n: float
    u_z_applied: float
    saturated: bool


class AdrcZ:
    """Direct ADRC altitude law, eq. (12), with thrust saturation and tilt guard.

    Parameters
    ----------
    mass_kg, k0z, k1z : float
        Mass and the gains of s² + k1z s + k0z.
    thrust_min_n, thrust_max_n : float
        Thrust saturation (N).
    tilt_cos_min : float
        Floor on cθcφ before dividing.
    """

    def __init__(self, mass_kg: float, k0z: float, k1z: float, thrust_min_n: float = 0.0,
                 thrust_max_n: float = 1e3, tilt_cos_min: float = 0.1):
        self._p = _zparams(mass_kg, k0z, k1z, thrust_min_n, thrust_max_n, tilt_cos_min)

    def __call__(self, ref: Sequence[float], z: float, z_hat2: float, z_hat3: float,
                 theta: float, phi: float) -> ZOutput:
        """Evaluate (12) with ref = (z*, ż*, z̈*) and the observer's ẑ2, ẑ3."""
        out = ffi.new("qa_adrc_z_out *")
        lib.qa_adrc_z(self._p, ffi.new("qa_real[3]", [float(v) for v in ref]), z, z_hat2, z_hat3, theta, phi, out)
        return ZOutput(out.u_z, out.thrust_n, out.u_z_applied, bool(out.saturated))


@dataclass(frozen=True)
class XYOutput:
    """Result of the x–y law: (u_x, u_y), angle references, applied (u_x, u_y)."""

    u: tuple
    theta_ref: float
    phi_ref: float
    u_applied: tuple
    saturated: bool


class AdrcXY:
    """Indirect ADRC x–y law, eq. (23), with the angle references (24)–(25).

    Parameters
    ----------
    k0, k1 : (float, float)
        Per-axis gains of s² + k1 s + k0.
    angle_max_rad : float
        Saturation of θ*, φ*.
    u_z_min : float
        Floor on u_z (m/s²).
    """

    def __init__(self, k0: Sequence[float], k1: Sequence[float], angle_max_rad: float = 0.5,
                 u_z_min: float = 1.0):
        self._p = ffi.new("qa_adrc_xy_params *", dict(k0=list(k0), k1=list(k1), angle_max_rad=angle_max_rad,
                                                       u_z_min=u_z_min))
        check(lib.qa_adrc_xy_check(self._p), "AdrcXY parameters")

    def __call__(self, ref_pos, ref_vel, ref_acc, q, vel_hat, xi_hat, u_z: float, psi: float) -> XYOutput:
        """Evaluate (23)–(25) for the x and y axes."""
        out = ffi.new("qa_adrc_xy_out *")
        a = [ffi.new("qa_real[2]", [float(v) for v in x]) for x in (ref_pos, ref_vel, ref_acc, q, vel_hat, xi_hat)]
        lib.qa_adrc_xy(self._p, *a, u_z, psi, out)
        return XYOutput((out.u[0], out.u[1]), out.theta_ref, out.phi_ref, (out.u_applied[0], out.u_applied[1]),
                        bool(out.saturated))


def angle_references(u_x: float, u_y: float, u_z: float, psi: float) -> tuple[float, float]:
    """θ*, φ* from (u_x, u_y, u_z, ψ), eqs. (24)–(25); u_z must be positive."""
    th, ph = ffi.new("qa_real *"), ffi.new("qa_real *")
    lib.qa_angle_references(u_x, u_y, u_z, psi, th, ph)
    return th[0], ph[0]


def xy_accel_from_angles(theta: float, phi: float, psi: float, u_z: float) -> tuple[float, float]:
    """(u_x, u_y) produced by (θ, φ, ψ, u_z), eq. (13)."""
    ux, uy = ffi.new("qa_real *"), ffi.new("qa_real *")
    lib.qa_xy_accel_from_angles(theta, phi, psi, u_z, ux, uy)
    return ux[0], uy[0]


class AttitudeAdrc:
    """Attitude ADRC law (32) for one angle: τ = −K1 η̂2 − K0 η1 − η̂3, saturated."""

    def __init__(self, k0: float, k1: float, tau_max: float = 1e3):
        self._p = ffi.new("qa_adrc_att_params *", dict(k0=k0, k1=k1, tau_max=tau_max))
        check(lib.qa_adrc_att_check(self._p), "AttitudeAdrc parameters")

    def __call__(self, err: float, err_rate_hat: float, gamma_hat: float) -> float:
        """τ for the measured error, the observer's rate estimate and Γ̂."""
        return lib.qa_adrc_attitude(self._p, err, err_rate_hat, gamma_hat)


class ContinuousTwisting:
    """Continuous-twisting law of §5 for one channel (state ν kept here).

    Parameters
    ----------
    L : float, optional
        Disturbance-derivative bound giving the default gains (7 L^(2/3), 5 L^(1/2), 2.3 L, 1.1 L).
    k1, k2, k3, k4 : float, optional
        Explicit gains, overriding ``L``.
    nu_max, out_max : float
        Bounds on the integral state and the output.
    """

    def __init__(self, L: float | None = 1.0, k1=None, k2=None, k3=None, k4=None,
                 nu_max: float = 1e3, out_max: float = 1e3):
        self._p = ffi.new("qa_ct_params *")
        if L is not None:
            check(lib.qa_ct_gains_from_L(L, self._p), "ContinuousTwisting(L)")
        for name, v in (("k1", k1), ("k2", k2), ("k3", k3), ("k4", k4)):
            if v is not None:
                setattr(self._p, name, v)
        self._p.nu_max, self._p.out_max = nu_max, out_max
        check(lib.qa_ct_check(self._p), "ContinuousTwisting parameters")
        self._s = ffi.new("qa_ct_state *")

    @property
    def gains(self) -> tuple[float, float, float, float]:
        """(k1, k2, k3, k4)."""
        return (self._p.k1, self._p.k2, self._p.k3, self._p.k4)

    @property
    def nu(self) -> float:
        """Integral state ν."""
        return self._s.nu

    def __call__(self, sigma: float, sigma_dot: float, ff: float, dt: float) -> float:
        """v for sliding variable σ, its rate, feedforward; advances ν by dt."""
        return lib.qa_ct_step(self._p, self._s, sigma, sigma_dot, ff, dt)


class RobustExactDifferentiator:
    """Levant's first-order robust exact differentiator for signals with |f̈| ≤ L."""

    def __init__(self, L: float):
        self._d = ffi.new("qa_red *")
        lib.qa_red_init(self._d, L)

    def __call__(self, f: float, dt: float) -> float:
        """Feed a sample, advance by dt, return the derivative estimate."""
        return lib.qa_red_step(self._d, f, dt)


class Pid:
    """PID with derivative on measurement, PT1-filtered D, clamped I and output."""

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, i_limit: float = 1e3,
                 out_limit: float = 1e3, d_cutoff_hz: float = 0.0):
        self._p = ffi.new("qa_pid_params *", dict(kp=kp, ki=ki, kd=kd, i_limit=i_limit, out_limit=out_limit,
                                                   d_cutoff_hz=d_cutoff_hz))
        check(lib.qa_pid_check(self._p), "Pid parameters")
        self._s = ffi.new("qa_pid_state *")

    def __call__(self, setpoint: float, meas: float, dt: float, rate_meas: float = float("nan")) -> float:
        """Output for setpoint and measurement over dt (rate_meas replaces differencing)."""
        return lib.qa_pid_step(self._p, self._s, setpoint, meas, rate_meas, dt)


@dataclass(frozen=True)
class OuterOutput:
    """One sample of the outer loop: setpoints for the inner loop and the estimates used."""

    thrust_n: float
    theta_ref: float
    phi_ref: float
    psi_ref: float
    yaw_rate_cmd: float
    u: tuple
    pos_hat: tuple
    vel_hat: tuple
    xi_hat: tuple
    sat_thrust: bool
    sat_angle: bool


class OuterLoop:
    """The outer ADRC position loop (observers + eqs. 12, 23–25 + heading loop) as used by
    the simulators and the real-time runtime.

    Parameters
    ----------
    params : mapping
        Fields of ``qa_outer_params``: period_s, observer_method, obs (3 × {r, lambda}),
        z, xy, k_psi, yaw_rate_max, g, estimator_form ("predictor", "current"),
        observer_input ("commanded", "attitude"), inner_lag_s.
    pos, vel : sequence of float, optional
        Initial position and velocity estimates (ẑ3 starts at −g).
    """

    def __init__(self, params: Mapping[str, Any], pos: Sequence[float] = (0.0, 0.0, 0.0),
                 vel: Sequence[float] = (0.0, 0.0, 0.0)):
        p = outer_loop_fields(params, "outer")
        self._p = ffi.new("qa_outer_params *")
        fill_struct(self._p, p, "outer")
        self._c = ffi.new("qa_outer *")
        check(lib.qa_outer_init(self._c, self._p, ffi.new("qa_real[3]", list(pos)), ffi.new("qa_real[3]", list(vel))),
              "OuterLoop parameters")
        self._pose = ffi.new("qa_real[6]")
        self._ref = ffi.new("qa_ref_sample *")
        self._out = ffi.new("qa_outer_output *")

    def set_latency(self, pose_latency_s: float, input_latency_s: float = 0.0) -> None:
        """Compensate a new loop delay from the next sample on (``qa_outer_set_latency``):
        the pose's age and the time from the loop's output to the drone, in s."""
        code = lib.qa_outer_set_latency(self._c, float(pose_latency_s), float(input_latency_s))
        if code == lib.QA_ERR_CAPACITY:   # the core's bound: more delay than its input history holds
            most = lib.QA_OUTER_MAX_DELAY * float(self._p.period_s)
            raise ConfigError(f"pose_latency_s + input_latency_s = {float(pose_latency_s) + float(input_latency_s):g} s: "
                              f"beyond the {lib.QA_OUTER_MAX_DELAY} periods ({most:g} s) the outer loop can compensate")
        check(code, f"OuterLoop latency (pose {pose_latency_s!r} s, input {input_latency_s!r} s)")

    @property
    def delay_samples(self) -> int:
        """The compensated loop delay in controller periods (0: none)."""
        return int(self._c.delay)

    def step(self, pose: Sequence[float], ref: Mapping[str, Any], fresh: bool = True) -> OuterOutput:
        """One controller sample.

        Parameters
        ----------
        pose : sequence of 6 float
            Measured (x, y, z, ψ, θ, φ).
        ref : mapping
            A reference sample (pos, vel, acc 3-vectors; jerk, snap 3-vectors, used by the
            inner-lag lead and the input-latency look-ahead, 0 when absent; yaw, yaw_rate),
            e.g. ``Reference(t)``.
        fresh : bool
            False when no new measurement arrived (the observers predict only).
        """
        for i in range(6):
            self._pose[i] = float(pose[i])
        r = self._ref
        for key in ("pos", "vel", "acc", "jerk", "snap"):
            arr = getattr(r, key)
            values = ref.get(key, (0.0, 0.0, 0.0)) if key in ("jerk", "snap") else ref[key]
            for i, v in enumerate(values):
                arr[i] = float(v)
        r.yaw = float(ref.get("yaw", 0.0))
        r.yaw_rate = float(ref.get("yaw_rate", 0.0))
        lib.qa_outer_step(self._c, self._pose, 1 if fresh else 0, r, self._out)
        o = self._out
        return OuterOutput(o.thrust_n, o.theta_ref, o.phi_ref, o.psi_ref, o.yaw_rate_cmd, tuple(o.u),
                           tuple(o.pos_hat), tuple(o.vel_hat), tuple(o.xi_hat), bool(o.sat_thrust),
                           bool(o.sat_angle))


def smooth_step(s: float) -> np.ndarray:
    """β(s) of §8 and its first four derivatives with respect to s."""
    d = ffi.new("qa_real[5]")
    lib.qa_smooth_step(s, d)
    return np.array(list(d))


# --------------------------------------------------------------------------- structs

def fill_struct(cdata: Any, values: Mapping[str, Any], path: str = "") -> None:
    """Copy a nested mapping into a cffi struct, field by field.

    Unknown keys, wrong shapes, non-numeric values and numbers the C type cannot hold
    (an integer beyond ``int``, a float beyond ``double``) raise :class:`ConfigError`
    naming the full dotted path, so configuration mistakes never reach the core silently.
    """
    ctype = ffi.typeof(cdata)
    if ctype.kind == "pointer":
        ctype = ctype.item
    fields = dict(ctype.fields)
    if not isinstance(values, Mapping):
        raise ConfigError(f"{path or 'configuration'} must be a table of fields, got {_short(values)}")
    for key, val in values.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in fields:
            raise ConfigError(f"unknown field {where!r}; allowed: {', '.join(sorted(fields))}")
        ftype = fields[key].type
        if ftype.kind == "struct":
            if not isinstance(val, Mapping):
                raise ConfigError(f"{where} must be a table of fields, got {_short(val)}")
            fill_struct(getattr(cdata, key), val, where)
        elif ftype.kind == "array":
            _fill_array(getattr(cdata, key), ftype, val, where)
        else:
            setattr(cdata, key, _number(val, where, ftype))


def _fill_array(arr: Any, ftype: Any, val: Any, where: str) -> None:
    """Copy a (possibly nested) list into a cffi array of numbers or structs."""
    if not isinstance(val, (Sequence, np.ndarray)) or isinstance(val, (str, bytes)):
        raise ConfigError(f"{where} must be a list of at most {ftype.length}, got {_short(val)}")
    if len(val) > ftype.length:
        raise ConfigError(f"{where} has {len(val)} entries; at most {ftype.length} allowed")
    for i, item in enumerate(val):
        if ftype.item.kind == "struct":
            fill_struct(arr[i], item, f"{where}[{i}]")
        elif ftype.item.kind == "array":
            _fill_array(arr[i], ftype.item, item, f"{where}[{i}]")
        else:
            arr[i] = _number(item, f"{where}[{i}]", ftype.item)


_FLOAT_TYPES = ("float", "double", "long double")


def _short(val: Any) -> str:
    """A value for a one-line message (:func:`quadadrc.validation.format_value`)."""
    from quadadrc.validation import format_value

    return format_value(val)


def _int_limits(ftype: Any) -> tuple[int, int]:
    """(least, greatest) value of an integer (or enum) C type."""
    bits = 8 * ffi.sizeof(ftype)
    if ftype.kind == "primitive" and (ftype.cname.startswith(("unsigned", "uint")) or ftype.cname == "_Bool"):
        return 0, 1 if ftype.cname == "_Bool" else (1 << bits) - 1
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


def _number(val: Any, where: str, ftype: Any):
    """``val`` as the Python number a C field of type ``ftype`` takes, or ConfigError."""
    if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{where} must be a number, got {_short(val)}")
    if ftype.kind == "enum" or ftype.kind == "primitive" and ftype.cname not in _FLOAT_TYPES:
        if isinstance(val, (float, np.floating)) and not (np.isfinite(val) and float(val) == int(val)):
            raise ConfigError(f"{where} must be an integer, got {_short(val)}")
        lo, hi = _int_limits(ftype)
        if not lo <= int(val) <= hi:
            raise ConfigError(f"{where} = {_short(val)}: out of range of the C {ftype.cname} ({lo} … {hi})")
        return int(val)
    try:
        return float(val)
    except OverflowError:
        raise ConfigError(f"{where} = {_short(val)}: too large for a C {ftype.cname}") from None


def struct_to_dict(cdata: Any) -> dict:
    """The inverse of :func:`fill_struct`: a nested dict of a cffi struct's fields."""
    ctype = ffi.typeof(cdata)
    if ctype.kind == "pointer":
        ctype = ctype.item
    out = {}
    for name, f in ctype.fields:
        v = getattr(cdata, name)
        if f.type.kind == "struct":
            out[name] = struct_to_dict(v)
        elif f.type.kind == "array":
            out[name] = _array_to_list(v, f.type)
        else:
            out[name] = v
    return out


def _array_to_list(v: Any, atype: Any) -> list:
    if atype.item.kind == "struct":
        return [struct_to_dict(x) for x in v]
    if atype.item.kind == "array":
        return [_array_to_list(x, atype.item) for x in v]
    return list(v)


class PaperPlant:
    """The paper's model, eqs. (1)–(4), for stepping outside the closed-loop runner.

    Parameters
    ----------
    params : mapping
        Fields of ``qa_paper_plant`` (mass_kg, ixx, iyy, izz, g, gyroscopic, dist).
    """

    def __init__(self, params: Mapping[str, Any]):
        self._p = ffi.new("qa_paper_plant *")
        fill_struct(self._p, params, "plant")
        check(lib.qa_paper_plant_check(self._p), "PaperPlant parameters")

    def xi(self, t: float, state: Sequence[float]) -> np.ndarray:
        """Lumped disturbances (ξx, ξy, ξz, ξψ, ξθ, ξφ) at (t, state)."""
        s = ffi.new("qa_real[]", [float(v) for v in state])
        out = ffi.new("qa_real[6]")
        lib.qa_paper_plant_xi(self._p, t, s, out)
        return np.array(list(out))

    def step(self, t: float, state: Sequence[float], thrust_n: float, tau: Sequence[float],
             dt: float, integrator: str = "euler") -> np.ndarray:
        """One fixed step with (F, τ) held; returns the new 12-state."""
        s = ffi.new("qa_real[]", [float(v) for v in state])
        lib.qa_paper_plant_step(self._p, t, s, thrust_n, ffi.new("qa_real[3]", list(tau)), dt,
                                _method(integrator, INTEGRATORS, "integrator"))
        return np.array(list(s))


class Reference:
    """A reference sequence (hold, Lissajous, circle, spiral, smooth polynomial segments).

    Parameters
    ----------
    segments : sequence of mapping
        Fields of ``qa_ref_segment``; ``kind`` may be a name ("hold", "lissajous",
        "circle", "poly", "spiral").
    """

    KINDS = {"hold": lib.QA_REF_HOLD, "lissajous": lib.QA_REF_LISSAJOUS,
             "circle": lib.QA_REF_CIRCLE, "poly": lib.QA_REF_POLY, "spiral": lib.QA_REF_SPIRAL}

    def __init__(self, segments: Sequence[Mapping[str, Any]]):
        self._r = ffi.new("qa_reference *")
        fill_struct(self._r, reference_fields(segments), "reference")
        check(lib.qa_reference_check(self._r), "Reference")
        self._sample = ffi.new("qa_ref_sample *")

    def __call__(self, t: float) -> dict:
        """Sample at t: pos, vel, acc, jerk, snap (3-vectors), yaw, yaw_rate, yaw_acc."""
        o = ffi.new("qa_ref_sample *")
        lib.qa_reference_eval(self._r, t, o)
        d = struct_to_dict(o)
        return {k: (np.array(v) if isinstance(v, list) else v) for k, v in d.items()}

    def sample(self, t: float) -> dict:
        """Sample at t as tuples, without the NumPy conversion (for the real-time loop):
        pos, vel, acc, jerk, snap (3-tuples), yaw, yaw_rate, what :meth:`OuterLoop.step`
        and the flight log read. Evaluated into one preallocated C sample."""
        o = self._sample
        lib.qa_reference_eval(self._r, t, o)
        return {"pos": tuple(o.pos), "vel": tuple(o.vel), "acc": tuple(o.acc), "jerk": tuple(o.jerk),
                "snap": tuple(o.snap), "yaw": o.yaw, "yaw_rate": o.yaw_rate}


def reference_fields(segments: Sequence[Mapping[str, Any]]) -> dict:
    """Turn a list of segment mappings (kind by name allowed) into ``qa_reference`` fields."""
    segs = []
    for i, seg in enumerate(segments):
        seg = dict(seg)
        kind = seg.get("kind", "hold")
        if isinstance(kind, str):
            if kind not in Reference.KINDS:
                raise ConfigError(f"reference[{i}].kind must be one of {sorted(Reference.KINDS)}, got {kind!r}")
            seg["kind"] = Reference.KINDS[kind]
        segs.append(seg)
    if not 1 <= len(segs) <= lib.QA_REF_MAX_SEGMENTS:
        raise ConfigError(f"reference needs 1 to {lib.QA_REF_MAX_SEGMENTS} segments, got {len(segs)}")
    return {"count": len(segs), "seg": segs}


# --------------------------------------------------------------------------- simulation

SIGNALS: tuple[str, ...] = tuple(ffi.string(lib.qa_signal_name(i)).decode() for i in range(lib.QA_SIG_COUNT))
OUTER_LAWS = {"adrc": lib.QA_OUTER_ADRC, "ct": lib.QA_OUTER_CT, "pid": lib.QA_OUTER_PID}
ATTITUDE_LAWS = {"adrc": lib.QA_ATT_ADRC, "ct": lib.QA_ATT_CT, "pid": lib.QA_ATT_PID}
RATE_SOURCES = {"true": lib.QA_RATE_TRUE, "red": lib.QA_RATE_RED}


def new_sim_config(values: Mapping[str, Any]) -> Any:
    """A ``qa_sim_config`` filled from a nested mapping with the C struct's field names.

    Names are accepted for the enumerations: ``outer``/``attitude`` ("adrc", "ct",
    "pid"), ``integrator`` ("euler", "rk4"), ``ct_rate_source`` ("true", "red"), those of
    ``outer_loop`` (:func:`outer_loop_fields`), and ``reference`` may be a list of segments.
    """
    v = dict(values)
    for key, table in (("outer", OUTER_LAWS), ("attitude", ATTITUDE_LAWS), ("integrator", INTEGRATORS),
                       ("ct_rate_source", RATE_SOURCES)):
        if key in v and isinstance(v[key], str):
            v[key] = _method(v[key], table, key)
    if "outer_loop" in v:
        v["outer_loop"] = outer_loop_fields(v["outer_loop"])
    if isinstance(v.get("reference"), (list, tuple)):
        v["reference"] = reference_fields(v["reference"])
    v.setdefault("log_every", 1)
    cfg = ffi.new("qa_sim_config *")
    fill_struct(cfg, v)
    return cfg


@dataclass
class SimResult:
    """Signals of one closed-loop run and its summary.

    Attributes
    ----------
    signals : dict of str to numpy.ndarray
        Every logged signal by name (units in the name: ``thrust_n``, ``x_m`` …).
    summary : dict
        Core summary: ``position_error_rms_m``, ``max_position_error_m``,
        ``orientation_error_rms_rad``, ``thrust_rms_n``, ``torque_rms``, ``steps``,
        ``diverged`` …
    """

    signals: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; available: {', '.join(self.signals)}") from None

    @property
    def t(self) -> np.ndarray:
        """Time of each row (s)."""
        return self.signals["t_s"]


def _summary_dict(s: Any) -> dict:
    d = struct_to_dict(s)
    d["diverged"] = bool(d["diverged"])
    return d


#: Default budget (GiB) for the logged signals of a run; a scenario sets ``run.memory_budget_gib``.
#: 4 GiB holds 40 s of the paper model at 1 ms for about 900 controllers, or one run of 2.5 h.
MEMORY_BUDGET_GIB = 4.0
#: The most steps the core runs in one call: ``qa_sim_check`` refuses more controller steps and
#: ``qa_flight_check`` more inner-loop steps (sim.c, flight_sim.c; a 32-bit long holds them).
MAX_STEPS = 2_000_000_000


class BudgetError(ConfigError):
    """The logged signals of a run would need more memory than its budget (nothing is allocated)."""


def log_bytes(rows: int, n_signals: int, runs: int = 1) -> int:
    """Bytes of ``runs`` signal-major float64 buffers of ``n_signals`` × ``rows``."""
    return int(rows) * int(n_signals) * 8 * int(runs)


def check_budget(nbytes: float, budget_gib: float, what: str) -> None:
    """Raise :class:`BudgetError` when ``nbytes`` exceeds ``budget_gib`` GiB.

    The message gives the size needed and names ``duration_s`` and ``log_every``, the
    two fields that set the number of logged rows.
    """
    if not nbytes <= budget_gib * 2**30:  # also refuses a NaN estimate
        raise BudgetError(f"{what} would need {nbytes / 2**30:.3g} GiB for its logged signals, over the "
                          f"memory budget of {budget_gib:g} GiB: shorten duration_s or raise log_every "
                          f"(or raise memory_budget_gib)")


def simulate(config: Mapping[str, Any] | Any, log: bool = True,
             memory_budget_gib: float = MEMORY_BUDGET_GIB) -> SimResult:
    """Run one scenario through the C core.

    Parameters
    ----------
    config : mapping or cffi ``qa_sim_config *``
        See :func:`new_sim_config`.
    log : bool
        Keep every signal (otherwise only the summary is computed).
    memory_budget_gib : float
        Refuse (before allocating) a log buffer larger than this.

    Returns
    -------
    SimResult

    Raises
    ------
    ConfigError, CoreError
        On an invalid configuration (nothing is run).
    BudgetError
        The log buffer would exceed ``memory_budget_gib`` (nothing is allocated or run).
    """
    cfg = config if isinstance(config, ffi.CData) else new_sim_config(config)
    signals, summary = run_stepper(cfg, lib.qa_sim_check, lib.qa_sim_rows, lib.qa_sim_run, "qa_sim_summary *",
                                   SIGNALS, "simulate", log, memory_budget_gib)
    return SimResult(signals, _summary_dict(summary))


def run_stepper(cfg: Any, check_fn: Any, rows_fn: Any, run_fn: Any, summary_ctype: str,
                names: Sequence[str], what: str, log: bool = True,
                memory_budget_gib: float = MEMORY_BUDGET_GIB) -> tuple[dict, Any]:
    """Check and run one of the core's whole-scenario steppers into a signal-major buffer.

    Parameters
    ----------
    cfg : cffi pointer
        The stepper's configuration.
    check_fn, rows_fn, run_fn : cffi functions
        The stepper's ``*_check``, ``*_rows`` and ``*_run``.
    summary_ctype : str
        C type of its summary, e.g. ``"qa_sim_summary *"``.
    names : sequence of str
        Signal names, one per buffer row.
    what : str
        Name used in error messages.
    log : bool
        Keep every signal; otherwise only the summary is filled.
    memory_budget_gib : float
        Largest log buffer allocated (GiB); a larger one raises :class:`BudgetError`.

    Returns
    -------
    (dict, cffi pointer)
        Signals by name (views into one buffer) and the summary.
    """
    check(check_fn(cfg), f"{what}: configuration")  # refuses step counts beyond MAX_STEPS
    summary = ffi.new(summary_ctype)
    if not log:
        check(run_fn(cfg, ffi.NULL, 0, summary), what)
        return {}, summary
    rows = rows_fn(cfg)
    check_budget(log_bytes(rows, len(names)), memory_budget_gib, what)
    buf = np.empty((len(names), rows), dtype=np.float64)
    check(run_fn(cfg, ffi.cast("qa_real *", buf.ctypes.data), rows, summary), what)
    return {name: buf[i, :summary.samples] for i, name in enumerate(names)}, summary


def simulate_batch(configs: Sequence[Mapping[str, Any] | Any], log: bool = False,
                   memory_budget_gib: float = MEMORY_BUDGET_GIB) -> list[SimResult]:
    """Run many scenarios in one core call (one vehicle each).

    Parameters
    ----------
    configs : sequence of mapping or ``qa_sim_config *``
        One configuration per vehicle.
    log : bool
        Keep every signal of every vehicle (memory: 58 signals × rows × 8 bytes each).
    memory_budget_gib : float
        Refuse (before allocating) a batch log buffer larger than this.

    Returns
    -------
    list of SimResult

    Raises
    ------
    BudgetError
        With ``log``, the buffer of every vehicle together would exceed the budget.
    """
    n = len(configs)
    arr = ffi.new("qa_sim_config[]", n)
    for i, c in enumerate(configs):
        cfg = c if isinstance(c, ffi.CData) else new_sim_config(c)
        check(lib.qa_sim_check(cfg), f"simulation configuration [{i}]")
        arr[i] = cfg[0]
    sums = ffi.new("qa_sim_summary[]", n)
    rows = max((lib.qa_sim_rows(ffi.addressof(arr, i)) for i in range(n)), default=0)
    if log:
        check_budget(log_bytes(rows, lib.QA_SIG_COUNT, n), memory_budget_gib, "simulate_batch")
        buf = np.empty((n, lib.QA_SIG_COUNT, rows), dtype=np.float64)
        check(lib.qa_sim_run_batch(arr, n, ffi.cast("qa_real *", buf.ctypes.data), rows, sums), "simulate_batch")
    else:
        # summaries only: the data-parallel stepper at the CPU's vector width (vehicles it
        # does not cover run scalar)
        check(lib.qa_host_sim_batch(arr, n, sums), "simulate_batch")
    out = []
    for i in range(n):
        m = sums[i].samples
        sig = {name: buf[i, j, :m] for j, name in enumerate(SIGNALS)} if log else {}
        out.append(SimResult(sig, _summary_dict(sums[i])))
    return out
