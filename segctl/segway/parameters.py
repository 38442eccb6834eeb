"""Physical parameters of the segway (thesis Table 3.1), as one validated model.

The simulator's compiled kernels take the parameters as a flat float64 array; the
order of that array is fixed by `PARAMETER_ORDER` and produced by `as_array`.
"""

from __future__ import annotations

import numpy as np
from pydantic import ConfigDict, Field

from segctl.schema import StrictModel

STATE_NAMES: tuple[str, ...] = ("alpha", "beta", "alpha_dot", "beta_dot")
"""Full state order everywhere (thesis Eq. 3.1.5): link angle, wheel angle, their rates."""

STATE_UNITS: tuple[str, ...] = ("rad", "rad", "rad/s", "rad/s")

DEFAULT_MAX_SUBSTEP = 0.02 / 18
"""Largest RK4 sub-step (s). 18 per 0.02 s: 16 reach 1.03e-4 at the corners of the required range (alpha_dot -7.4, beta_dot 18.4, saturated input), above the 1e-4 bound of segway-model.md; 18 give 6e-5."""
DEFAULT_INTEGRATOR = "rk4"
"""The learners' and the environment's integrator (segway/dynamics.py: INTEGRATORS)."""

PARAMETER_ORDER: tuple[str, ...] = (
    "link_inertia",
    "link_mass",
    "wheel_inertia",
    "wheel_mass",
    "gravity",
    "link_half_length",
    "wheel_radius",
    "rolling_friction",
    "joint_friction",
    "torque_constant",
    "back_emf_constant",
    "rotor_resistance",
    "gear_ratio",
    "input_gain",
    "max_input",
)


class SegwayParameters(StrictModel):
    """Table 3.1 of the thesis; every value must be positive.

    `input_gain` (N_s, volts) is the motor voltage at full input: V = N_s / u_max * u
    (segway-model.md), and `max_input` is u_max = 5.
    """

    model_config = ConfigDict(frozen=True)

    link_inertia: float = Field(2.60e-2, gt=0, description="I_b, kg m^2")
    link_mass: float = Field(2.55, gt=0, description="m_b, kg")
    wheel_inertia: float = Field(4.54e-4, gt=0, description="I_W, kg m^2")
    wheel_mass: float = Field(0.3, gt=0, description="m_W, kg")
    gravity: float = Field(9.81, gt=0, description="g, m/s^2")
    link_half_length: float = Field(0.138, gt=0, description="l, m")
    wheel_radius: float = Field(0.055, gt=0, description="r, m")
    rolling_friction: float = Field(6.5e-3, ge=0, description="b_g, N m s")
    joint_friction: float = Field(1e-4, ge=0, description="b_j, N m s")
    torque_constant: float = Field(3.15e-2, gt=0, description="K_t, N m / A")
    back_emf_constant: float = Field(3.15e-2, ge=0, description="k_e, V s / rad")
    rotor_resistance: float = Field(5.21, gt=0, description="R_m, ohm")
    gear_ratio: float = Field(35.0, gt=0, description="N_g")
    input_gain: float = Field(25.0, gt=0, description="N_s, V at full input")
    max_input: float = Field(5.0, gt=0, description="u_max; u is clipped to [-u_max, u_max]")

    def as_array(self) -> np.ndarray:
        """The parameters as the flat array the compiled kernels read."""
        return np.array([getattr(self, name) for name in PARAMETER_ORDER], dtype=np.float64)

    def without_losses(self) -> "SegwayParameters":
        """The same segway with friction and back EMF off (a conservative system)."""
        return self.model_copy(
            update={"rolling_friction": 0.0, "joint_friction": 0.0, "back_emf_constant": 0.0}
        )
