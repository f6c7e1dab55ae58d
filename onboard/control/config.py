"""Typed configuration of the contract-driven MPC (units in the names; defaults that fly)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Vec3 = tuple[float, float, float]


class ControllerConfig(BaseModel):
    """Everything the onboard controller needs besides the contract table and the plan.

    Frames: ENU, metres, seconds. W (the disturbance set) is the box of unmodelled
    accelerations ``disturbance_accel_mps2`` held over a period (wind, model error).
    """

    model_config = ConfigDict(extra="forbid")

    period_s: float = Field(0.05, gt=0, description="control (and camera) period h, s")
    horizon: int = Field(20, ge=2, le=200, description="MPC horizon N, periods")
    lag_s: float = Field(0.0, ge=0, description="attitude-loop lag τ, s (0: double integrator)")
    a_max_mps2: Vec3 = (3.0, 3.0, 3.0)
    workspace_min_m: Vec3 = (-1e3, -1e3, -1e3)
    workspace_max_m: Vec3 = (1e3, 1e3, 1e3)
    velocity_error_mps: float = Field(0.05, ge=0, description="bound of the velocity estimate's error")
    accel_error_mps2: float = Field(0.2, ge=0, description="bound of the acceleration estimate's error (lag model)")
    disturbance_accel_mps2: Vec3 = (0.2, 0.2, 0.1)
    q_position: float = Field(10.0, gt=0)
    q_velocity: float = Field(1.0, ge=0)
    r_input: float = Field(0.1, gt=0)
    q_terminal_factor: float = Field(10.0, ge=1)
    alpha: float = Field(0.0, ge=0, description="weight of the setting's cost π (W or CPU share)")
    poles_rad_s: tuple[float, float] = Field((2.0, 6.0), description="ancillary feedback poles (continuous, rad/s)")
    delay_state_pole: float = Field(0.3, ge=0, lt=1, description="discrete pole of the held-input state")
    lag_pole_rad_s: float = Field(12.0, gt=0, description="third pole for the lag model, rad/s")
    policy: Literal["robust", "chance"] = "robust"
    risk_zeta: float = Field(0.82, gt=0, lt=1, description="SAMPC: chance constraints at level 1 − ζ")
    jerk_bound_mps3: float = Field(10.0, ge=0, description="reference jerk bound (terminal set)")
    snap_bound_mps4: float = Field(100.0, ge=0, description="reference snap bound (terminal set)")
    solver_margin_m: float = Field(2e-3, ge=0, description="extra tightening for the QP solver's tolerance")
    history_blocks: int = Field(10, ge=1, description="recent steps kept exactly in the deviation bound")
    slack_weight: float = Field(1e2, gt=0, description="soft fallback: cost per metre of tube violation")
    brake_gain_per_s: float = Field(2.0, gt=0, description="last resort: u = −gain · v")
    expected_error_cost: bool = Field(True, description="add N·tr(Q Σ_dev) of each setting to its cost")
    prune: bool = Field(True, description="skip a setting whose constant cost alone exceeds the best total")
    osqp_eps: float = Field(1e-5, gt=0)
    osqp_max_iter: int = Field(500, ge=25, description="a hard QP unsolved by then counts as infeasible")

    @model_validator(mode="after")
    def _check(self) -> "ControllerConfig":
        if any(a <= 0 for a in self.a_max_mps2):
            raise ValueError("a_max_mps2 must be positive on every axis")
        if any(lo >= hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError("workspace_min_m must be below workspace_max_m on every axis")
        if any(p <= 0 for p in self.poles_rad_s) or self.poles_rad_s[0] == self.poles_rad_s[1]:
            raise ValueError("poles_rad_s must be two distinct positive rates")
        return self
