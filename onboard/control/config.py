"""Typed configuration of the contract-driven MPC (units in the names; defaults that fly)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from onboard.control.model import AxisModel
from wire.vehicle_model import VehicleModel

Vec3 = tuple[float, float, float]


class ControllerConfig(BaseModel):
    """Everything the onboard controller needs besides the contract table and the plan.

    Frames: ENU, metres, seconds. W (the disturbance set) is the box of unmodelled
    accelerations ``disturbance_accel_mps2`` held over a period (wind, model error); an
    identified vehicle model (:meth:`with_vehicle_model`) sets it with the axis models.
    Per-axis fields accept one number for all three axes.

    α (``alpha``, per W) prices the estimator: a setting's cost is J* + N·tr(Q Σ_dev) + α π —
    the nominal tracking cost over the horizon (``q_position`` per m² of squared position
    error, per period), the expected cost of the setting's estimation noise, and its power π
    in W (measured, or its CPU share of a period times ``core_power_w``). With α = 1, one
    watt weighs as much as a squared error of 1/(q_position·N) = 0.005 m² summed over the
    horizon (7 cm RMS over a second), far more than the few mm² by which the settings'
    noise costs differ: the cheapest setting that is admissible flies, and where the tube
    ahead narrows below its bound the controller moves to one whose bound fits.
    """

    model_config = ConfigDict(extra="forbid")

    period_s: float = Field(0.05, gt=0, description="control (and camera) period h, s")
    horizon: int = Field(20, ge=2, le=200, description="MPC horizon N, periods")
    lag_s: Vec3 = Field((0.0, 0.0, 0.0), description="attitude-loop lag τ per axis, s (0: double integrator)")
    drag_per_s: Vec3 = Field((0.0, 0.0, 0.0), description="linear drag c per axis, 1/s")
    dead_time_s: Vec3 = Field((0.0, 0.0, 0.0), description="setpoint dead time θ per axis, s (below h "
                              "with actuation after_estimate)")
    actuation: Literal["after_estimate", "at_tick"] = Field(
        "after_estimate", description="when an input starts to act: 'after_estimate', δ (the setting's "
        "delay) + θ after its frame (time-triggered, method.md §4); 'at_tick', θ after the tick, the "
        "estimate carried to the tick (the onboard service)")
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
    alpha: float = Field(1.0, ge=0, description="weight of the setting's power π, per W")
    core_power_w: float = Field(2.0, gt=0, description="power of one busy core, W: π of a setting whose "
                                "table has no power (its CPU share of a period times this)")
    gain: Literal["lqr", "poles"] = Field("lqr", description="ancillary feedback: discrete LQR, or poles_rad_s")
    lqr_q: tuple[float, float, float] = Field((100.0, 10.0, 0.0), description="LQR weights on p, v, a deviations")
    lqr_r: float = Field(1.0, gt=0, description="LQR weight on the feedback input")
    terminal_pos_m: float = Field(0.005, gt=0, description="extent of the terminal set around the model-consistent reference, m")
    poles_rad_s: tuple[float, float] = Field((2.0, 6.0), description="ancillary feedback poles (continuous, rad/s)")
    delay_state_pole: float = Field(0.3, ge=0, lt=1, description="discrete pole of the held-input state")
    lag_pole_rad_s: float = Field(12.0, gt=0, description="third pole for the lag model, rad/s")
    policy: Literal["robust", "chance"] = "robust"
    risk_zeta: float = Field(0.82, gt=0, lt=1, description="SAMPC: chance constraints at level 1 − ζ")
    jerk_bound_mps3: float = Field(10.0, ge=0, description="reference jerk bound (terminal set)")
    snap_bound_mps4: float = Field(100.0, ge=0, description="reference snap bound (terminal set)")
    solver_margin_m: float = Field(2e-3, ge=0, description="extra tightening for the QP solver's tolerance")
    admit_margin_m: float = Field(0.003, ge=0, description="room a setting not flown last period needs to be "
                                  "admitted (hysteresis: the deviation bound's boxed old part grows a little "
                                  "beyond its prediction)")
    history_blocks: int = Field(40, ge=1, description="recent steps kept exactly in the deviation bound")
    slack_weight: float = Field(1e2, gt=0, description="soft fallback: cost per metre of tube violation")
    brake_gain_per_s: float = Field(2.0, gt=0, description="last resort: u = −gain · v")
    expected_error_cost: bool = Field(True, description="add N·tr(Q Σ_dev) of each setting to its cost")
    prune: bool = Field(True, description="skip a setting whose constant cost plus its unconstrained optimum "
                        "(a bound of its J*) exceeds the best total")
    osqp_eps: float = Field(1e-5, gt=0)
    osqp_max_iter: int = Field(500, ge=25, description="a hard QP unsolved by then counts as infeasible")

    @field_validator("lag_s", "drag_per_s", "dead_time_s", "disturbance_accel_mps2", "a_max_mps2", mode="before")
    @classmethod
    def _one_for_all_axes(cls, value):
        return (value, value, value) if isinstance(value, (int, float)) else value

    def actuation_delay_s(self, estimate_delay_s: float) -> float:
        """s from the tick to the moment an input decided on an estimate of that delay starts
        to act, before the dead time θ: the estimate's delay (``after_estimate``) or none
        (``at_tick``: the decision is taken at the tick on the estimate carried to it)."""
        return estimate_delay_s if self.actuation == "after_estimate" else 0.0

    def axis_models(self) -> list[AxisModel]:
        """The x, y, z axis models."""
        return [AxisModel(lag_s=l, drag_per_s=c, dead_time_s=d)
                for l, c, d in zip(self.lag_s, self.drag_per_s, self.dead_time_s)]

    def with_vehicle_model(self, model: VehicleModel, bias_compensated: bool = False) -> "ControllerConfig":
        """This configuration with an identified model's axes and its W (``bias_compensated``:
        the W left when the controller's law cancels the model's bias, fbl-rmpc's)."""
        if abs(model.control_period_s - self.period_s) > 1e-9:
            raise ValueError(f"the vehicle model was identified at a {model.control_period_s} s period, "
                             f"the controller runs at {self.period_s} s")
        w_field = "w_compensated_mps2" if bias_compensated else "w_mps2"
        if bias_compensated and any(model.axes[a].w_compensated_mps2 is None for a in model.axes):
            raise ValueError("the vehicle model has no W with its bias compensated (w_compensated_mps2): "
                             "identify it again with this version of logicflight identify")
        return self.model_validate({**self.model_dump(), "lag_s": model.per_axis("lag_s"),
                                    "drag_per_s": model.per_axis("drag_per_s"),
                                    "dead_time_s": model.per_axis("dead_time_s"),
                                    "disturbance_accel_mps2": model.per_axis(w_field)})

    @model_validator(mode="after")
    def _check(self) -> "ControllerConfig":
        if any(v < 0 for v in (*self.lag_s, *self.drag_per_s, *self.dead_time_s, *self.disturbance_accel_mps2)):
            raise ValueError("lag_s, drag_per_s, dead_time_s and disturbance_accel_mps2 must be >= 0")
        if any(l > 0 for l in self.lag_s) and not all(l > 0 for l in self.lag_s):
            raise ValueError("lag_s must be positive on every axis or zero on every axis")
        if self.actuation == "after_estimate" and any(d >= self.period_s for d in self.dead_time_s):
            raise ValueError(f"dead_time_s must be below the period ({self.period_s} s) on every axis when "
                             f"actuation is after_estimate (at_tick predicts over whole periods)")
        if any(d >= (self.horizon - 1) * self.period_s for d in self.dead_time_s):
            raise ValueError(f"dead_time_s must be below horizon − 1 periods ({(self.horizon - 1) * self.period_s:g} s) "
                             f"on every axis: the controller predicts over the whole periods of it")
        if any(a <= 0 for a in self.a_max_mps2):
            raise ValueError("a_max_mps2 must be positive on every axis")
        if any(lo >= hi for lo, hi in zip(self.workspace_min_m, self.workspace_max_m)):
            raise ValueError("workspace_min_m must be below workspace_max_m on every axis")
        if any(p <= 0 for p in self.poles_rad_s) or self.poles_rad_s[0] == self.poles_rad_s[1]:
            raise ValueError("poles_rad_s must be two distinct positive rates")
        return self
