"""The plants a scenario simulates: the paper's model (eqs. 1–4) and the rigid body with
rotors of the flight experiment (``rigid_body.h``), discriminated on ``plant.model``."""
from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from quadadrc.config.base import FiniteFloat, NonNegativeFloat, NonNegativeVec3, PositiveFloat, Strict
# gravity of the rigid body and of LAB.toml's controller (the core's QA_G); the paper model's is plant.g_mps2
from quadadrc.core import G_MPS2  # noqa: F401

__all__ = ["InertiaSpec", "PaperPlantSpec", "RigidInertiaSpec", "RigidPlantSpec", "PlantSpec", "G_MPS2"]



class InertiaSpec(Strict):
    """Principal moments of inertia (kg·m²), used by the gyroscopic terms of ξη (§1)."""

    xx: PositiveFloat
    yy: PositiveFloat
    zz: PositiveFloat


class PaperPlantSpec(Strict):
    """The paper's model, eqs. (1)–(4): point mass with thrust and τ as angular accelerations."""

    model: Literal["paper"]
    mass_kg: PositiveFloat
    inertia_kgm2: InertiaSpec
    g_mps2: PositiveFloat = G_MPS2
    gyroscopic: bool = True


class RigidInertiaSpec(Strict):
    """Body-frame inertia about the centre of mass (kg·m²): principal moments and products."""

    xx: PositiveFloat
    yy: PositiveFloat
    zz: PositiveFloat
    xy: FiniteFloat = 0.0
    xz: FiniteFloat = 0.0
    yz: FiniteFloat = 0.0

    def matrix(self) -> list[list[float]]:
        """The symmetric 3 × 3 matrix."""
        return [[self.xx, self.xy, self.xz], [self.xy, self.yy, self.yz], [self.xz, self.yz, self.zz]]


class RigidPlantSpec(Strict):
    """Rigid body with four rotors (``rigid_body.h``): the flight experiment's plant (§8).

    6-DoF Newton–Euler, rotors f_i = k ω_i² and yaw moments c ω_i², first-order motor lag
    between ω_min (command 0) and ω_max (command 1), linear and quadratic body drag on the
    air-relative velocity, rotational damping. Motor order and spin as in Betaflight
    QUADX / QUADP (``spin_dir``: +1 counter-clockwise seen from above, −1 clockwise).
    """

    model: Literal["rigid"]
    frame: Literal["x", "plus"] = "x"
    mass_kg: PositiveFloat
    inertia_kgm2: RigidInertiaSpec
    arm_m: PositiveFloat
    k_thrust: PositiveFloat
    c_yaw: PositiveFloat
    spin_dir: Annotated[list[Literal[-1, 1]], Field(min_length=4, max_length=4)] = [-1, 1, 1, -1]
    motor_tau_s: NonNegativeFloat
    omega_min_rad_s: NonNegativeFloat
    omega_max_rad_s: PositiveFloat
    drag_lin: NonNegativeVec3
    drag_quad: NonNegativeVec3
    drag_rot: NonNegativeVec3 = [0.0, 0.0, 0.0]
    integrator: Literal["euler", "rk4"] = "rk4"
    ground_z_m: FiniteFloat | None = Field(
        None, description="floor: lowest centre-of-mass height; None: no floor")

    @model_validator(mode="after")
    def _speeds(self) -> "RigidPlantSpec":
        if self.omega_max_rad_s <= self.omega_min_rad_s:
            raise PydanticCustomError(
                "omega_range", "must exceed omega_min_rad_s = {lo}",
                {"field": "omega_max_rad_s", "value": self.omega_max_rad_s, "lo": self.omega_min_rad_s})
        return self


#: Discriminated on ``model``: "paper" (eqs. 1–4, :class:`~quadadrc.config.scenario.ScenarioSpec`)
#: or "rigid" (rigid body with rotors behind a Betaflight-like inner loop,
#: :class:`~quadadrc.config.flight.FlightScenarioSpec`).
PlantSpec = Annotated[Union[PaperPlantSpec, RigidPlantSpec], Field(discriminator="model")]
