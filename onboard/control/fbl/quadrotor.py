r"""The quadrotor at attitude level: feedback linearisation of the thrust-attitude map.

Translational dynamics (world ENU, body FLU, metres, seconds)::

    p̈ = (T/m) R e₃ − g e₃ − C ṗ + w

with the collective thrust T and the attitude R (body → world) as the inputs, C = diag(c) a
linear drag and w the disturbance. PX4 takes the thrust as a fraction t ∈ [0, 1] of its
maximum (SET_ATTITUDE_TARGET, MAVSDK ``offboard.set_attitude``); the specific thrust is
T/m = g t / t_hover with t_hover the fraction that hovers (PX4's ``MPC_THR_HOVER``): the
linear thrust model of PX4's own position controller.

The linearising law, for the acceleration v the MPC commands::

    f = v − b + g e₃ + C v̂        (the specific thrust needed; v̂ the velocity estimate)
    t = t_hover ‖f‖ / g,   R = the attitude whose z axis is f/‖f‖, heading ψ

(b: the constant acceleration the identification found — the hover thrust's error, a
steady wind through the drag — compensated as measured on the calibration flight) gives
p̈ = v + C (v̂ − ṗ) + w: per axis a double integrator in z = x = (p, ṗ) (T is the
identity, so an estimate's error maps one to one into z), which the contract-driven tube MPC
(:class:`onboard.control.rampc.ContractMPC`) plans on. Approximations, each covered where
stated:

* the attitude loop is not instantaneous: its dead time and lag are identified on flights
  through this law (``logicflight identify``) and are part of the linear model;
* the thrust model's error (t_hover, the rotors' nonlinearity) and the lag's mismatch are
  in the identified W;
* the drag compensation from the estimate adds C ε_v, ε_v the velocity estimate's error
  bound (``velocity_error_mps``): added to W (:func:`fbl_controller_config`).

Input constraints: the thrust within its limits and the tilt within θ_max for every v in a
box |v_i| ≤ A_i and every velocity |v̂_i| ≤ V_i that the flight can reach
(:func:`acceleration_box`: the configured ``a_max_mps2`` box scaled down until it fits, an
inner approximation of the admissible set of v, which is not a box; V from the reference's
speed, the tube's velocity deviation bound and the estimate's error,
:meth:`FblQuadrotorMPC.start` — the nominal's velocity is taken as the reference's, which
the nominal tracks but no QP row bounds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard.control.config import ControllerConfig
from onboard.control.ingredients import matrix_powers
from onboard.control.rampc import ContractMPC
from onboard.reference import Reference
from onboard.vehicle.frames import attitude_with_thrust_axis
from wire.contracts import ContractTable

G = 9.81  # m/s²


class AttitudeConfig(BaseModel):
    """The thrust-attitude map and its limits (the onboard config's ``attitude``).

    ``hover_thrust`` None: the autopilot's ``MPC_THR_HOVER``, read before take-off.
    """

    model_config = ConfigDict(extra="forbid")
    hover_thrust: float | None = Field(None, gt=0, lt=1, description="thrust fraction that hovers")
    thrust_max: float = Field(0.9, gt=0, le=1, description="largest thrust fraction commanded (the rest "
                              "is the attitude loop's headroom)")
    min_lift_g: float = Field(0.4, gt=0, lt=1, description="least vertical specific thrust, in g (the "
                              "vehicle never falls freely: attitude authority)")
    tilt_max_deg: float = Field(40.0, gt=0, lt=80, description="largest tilt commanded, degrees (PX4's "
                                "MPC_TILTMAX_AIR is 45)")
    drag_per_s: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="linear drag C the law "
                                                   "compensates, 1/s (0: the identified model carries it)")
    bias_mps2: tuple[float, float, float] | None = Field(None, description="constant acceleration b the law "
                                                         "compensates, ENU m/s² (None: the identified model's "
                                                         "bias, 0 without a model)")
    rate_hz: float = Field(100.0, ge=20, le=250, description="attitude setpoints per second: the law runs "
                           "at this rate from the latest velocity, the MPC's v held over its period")

    @model_validator(mode="after")
    def _check(self) -> "AttitudeConfig":
        if any(c < 0 for c in self.drag_per_s):
            raise ValueError("attitude.drag_per_s must be >= 0")
        if self.hover_thrust is not None and self.hover_thrust >= self.thrust_max:
            raise ValueError(f"attitude.hover_thrust ({self.hover_thrust}) must be below thrust_max "
                             f"({self.thrust_max})")
        return self

    def law(self, hover_thrust: float | None = None, model_bias_mps2=None) -> "AttitudeLaw":
        """The law with ``hover_thrust`` (the autopilot's) where none is configured and the
        identified model's ``model_bias_mps2`` ((3,) ENU m/s², or None) where no bias is."""
        hover = self.hover_thrust if self.hover_thrust is not None else hover_thrust
        if hover is None or not 0 < hover < self.thrust_max:
            raise ValueError(f"the hover thrust must be in (0, {self.thrust_max}) (thrust_max), got {hover}")
        bias = self.bias_mps2 if self.bias_mps2 is not None else model_bias_mps2
        return AttitudeLaw(hover, self.thrust_max, self.min_lift_g, math.radians(self.tilt_max_deg),
                           np.array(self.drag_per_s, float), np.zeros(3) if bias is None else np.array(bias, float))


@dataclass(frozen=True)
class AttitudeLaw:
    """The linearising law's parameters: the thrust model and what it may command, and what it
    compensates. Units: fractions of the maximum thrust, g, radians, 1/s, m/s² (ENU)."""

    hover_thrust: float
    thrust_max: float
    min_lift_g: float
    tilt_max_rad: float
    drag_per_s: np.ndarray  # (3,) C
    bias_mps2: np.ndarray  # (3,) b

    @property
    def max_specific_thrust_mps2(self) -> float:
        """‖f‖ at ``thrust_max``, m/s²."""
        return G * self.thrust_max / self.hover_thrust


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the law commands: the attitude (body FLU → world ENU, (3, 3)), the thrust
    fraction, and whether the thrust or the tilt had to be limited."""

    R_enu_flu: np.ndarray
    thrust: float
    limited: bool


def thrust_attitude(v_mps2: np.ndarray, velocity_mps: np.ndarray, yaw_rad: float,
                    law: AttitudeLaw) -> AttitudeSetpoint:
    """The linearising law: the attitude and thrust fraction that give the acceleration
    ``v_mps2`` (ENU, (3,)) at the velocity ``velocity_mps`` (ENU, (3,); its drag and the bias
    compensated; a component that is not finite compensates none) with heading ``yaw_rad``. Outside the limits the specific thrust is cut to them: the lift
    first (``min_lift_g``), then the tilt (keeping the lift), then the length (``thrust_max``)."""
    velocity = np.asarray(velocity_mps, float)
    velocity = np.where(np.isfinite(velocity), velocity, 0.0)  # unknown: no drag compensated
    f = np.asarray(v_mps2, float) - law.bias_mps2 + law.drag_per_s * velocity
    f[2] += G
    limited = False
    if f[2] < law.min_lift_g * G:
        f[2], limited = law.min_lift_g * G, True
    horizontal = math.hypot(f[0], f[1])
    room = f[2] * math.tan(law.tilt_max_rad)
    if horizontal > room:
        f[:2] *= room / horizontal
        limited = True
    norm = float(np.linalg.norm(f))
    if norm > law.max_specific_thrust_mps2:
        f *= law.max_specific_thrust_mps2 / norm
        norm, limited = law.max_specific_thrust_mps2, True
    zx, zy, zz = (f / norm).tolist()
    return AttitudeSetpoint(attitude_with_thrust_axis(zx, zy, zz, yaw_rad), law.hover_thrust * norm / G,
                            limited)


def acceleration_of(R_enu_flu: np.ndarray, thrust: float, velocity_mps: np.ndarray,
                    law: AttitudeLaw) -> np.ndarray:
    """The model's acceleration (ENU, (3,)) at an attitude and thrust fraction, with the drag
    and the bias the law compensates (the forward map of :func:`thrust_attitude`)."""
    a = G * thrust / law.hover_thrust * np.asarray(R_enu_flu, float)[:, 2]
    a[2] -= G
    return a - law.drag_per_s * np.asarray(velocity_mps, float) + law.bias_mps2


def box_fits(law: AttitudeLaw, half_widths_mps2: np.ndarray, speed_bound_mps: np.ndarray) -> bool:
    """Whether the law meets every commanded acceleration |v_i| ≤ ``half_widths_mps2[i]``
    without limiting, at every velocity |v̂_i| ≤ ``speed_bound_mps[i]``.

    With D_i = c_i V_i + |b_i| (the largest drag and bias terms), every specific thrust f in
    the box has |f_x| ≤ A_x + D_x, |f_y| ≤ A_y + D_y and f_z ∈ [g − A_z − D_z, g + A_z + D_z];
    the corners are the worst case of each limit: the lift g − A_z − D_z ≥ min_lift·g, the tilt
    ‖(A_x + D_x, A_y + D_y)‖ ≤ (g − A_z − D_z) tan θ_max, the thrust
    ‖(A_x + D_x, A_y + D_y, g + A_z + D_z)‖ ≤ ‖f‖_max."""
    A = np.asarray(half_widths_mps2, float)
    E = A + law.drag_per_s * np.asarray(speed_bound_mps, float) + np.abs(law.bias_mps2)
    lift, top, horizontal = G - E[2], G + E[2], math.hypot(E[0], E[1])
    return (lift >= law.min_lift_g * G and horizontal <= lift * math.tan(law.tilt_max_rad)
            and math.hypot(horizontal, top) <= law.max_specific_thrust_mps2)


def acceleration_box(law: AttitudeLaw, speed_bound_mps: np.ndarray, want_mps2: np.ndarray,
                     need_mps2: np.ndarray | None = None) -> np.ndarray:
    """(3,) half-widths A ≤ ``want_mps2`` of a box of commanded accelerations that the law
    meets without limiting at every velocity |v̂_i| ≤ ``speed_bound_mps[i]`` (:func:`box_fits`):
    A(s) = min(s·d, want) along the direction d = ``need_mps2`` (what the tube MPC needs per
    axis; default the wanted box itself) for the largest s that fits (bisection, to 1e-4 of
    the wanted box). ValueError when not even a small box fits (the drag and the bias alone
    break a limit at these speeds)."""
    want = np.asarray(want_mps2, float)
    if box_fits(law, want, speed_bound_mps):
        return want
    d = want if need_mps2 is None else np.maximum(np.asarray(need_mps2, float), 1e-6)
    lo, hi = 0.0, float(np.max(want / d))
    if not box_fits(law, np.minimum(1e-4 * hi * d, want), speed_bound_mps):
        raise ValueError(f"the thrust and tilt limits leave no acceleration at speeds up to "
                         f"{np.max(speed_bound_mps):.2f} m/s (drag {np.round(law.drag_per_s, 2).tolist()} /s, "
                         f"bias {np.round(law.bias_mps2, 2).tolist()} m/s², tilt ≤ "
                         f"{math.degrees(law.tilt_max_rad):g}°, thrust ≤ {law.thrust_max:g})")
    while hi - lo > 1e-4 * float(np.max(want / d)):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if box_fits(law, np.minimum(mid * d, want), speed_bound_mps) else (lo, mid)
    return np.minimum(lo * d, want)


def fbl_controller_config(cfg: ControllerConfig, attitude: AttitudeConfig) -> ControllerConfig:
    """The tube MPC's configuration on the linearised quadrotor: ``cfg`` (the axes identified
    through the law) with W grown by the drag compensation's error C ε_v."""
    extra = np.array(attitude.drag_per_s) * cfg.velocity_error_mps
    w = np.array(cfg.disturbance_accel_mps2) + extra
    return cfg.model_copy(update={"disturbance_accel_mps2": tuple(float(x) for x in w)})


def velocity_deviation_bound(mpc: ContractMPC) -> np.ndarray:
    """(3,) the largest stationary velocity deviation (m/s) of the tube MPC's settings: the
    sum over j of |e_v Φ^j G| (the new deviations of every step, carried by the loop), the
    velocity counterpart of ``stationary_pos``."""
    worst = np.zeros(3)
    for g in mpc.ings:
        for a in range(3):
            P = matrix_powers(g.Phi[a], 1, g.name)
            worst[a] = max(worst[a], float(np.abs(np.einsum("lj,jg->lg", P[:, 1, :], g.G[a])).sum()))
    return worst


class FblQuadrotorMPC(ContractMPC):
    """FBL-RMPC for the quadrotor: the contract-driven tube MPC (the same contract choice
    per period as RAMPC) on the linearised translational dynamics, its input box from the
    thrust and tilt limits at the speeds the plan reaches, and the linearising law that turns
    the decided acceleration into an attitude and thrust setpoint.

    Args:
        table: the estimator's contract table.
        cfg: the MPC's configuration; its axes are those identified through the law.
        attitude: the law's configuration.
        hover_thrust: the autopilot's hover thrust fraction, used where ``attitude`` has none.
        model_bias_mps2: the identified model's constant acceleration (3,), compensated where
            ``attitude`` gives no bias.
        only: fly one setting (the fixed baseline).
    """

    def __init__(self, table: ContractTable, cfg: ControllerConfig, attitude: AttitudeConfig,
                 hover_thrust: float | None = None, model_bias_mps2=None, only: str | None = None) -> None:
        super().__init__(table, fbl_controller_config(cfg, attitude), only=only)
        self.name = "fbl-rmpc" if only is None else f"fbl:{only}"
        self.attitude = attitude
        self.law = attitude.law(hover_thrust, model_bias_mps2)
        self._v_dev = velocity_deviation_bound(self)
        self.yaw_rad = 0.0

    def speed_bound_mps(self, reference: Reference) -> np.ndarray:
        """(3,) the speeds the flight can reach per axis: the reference's, the velocity
        deviation bound and the velocity estimate's error."""
        return np.abs(reference.v_mps).max(axis=0) + self._v_dev + self.cfg.velocity_error_mps

    @property
    def input_box_mps2(self) -> np.ndarray:
        """(3,) the half-widths of the commanded acceleration's box this plan flies with."""
        return self._a_max.copy()

    def input_need_mps2(self) -> np.ndarray:
        """(3,) what the tube MPC needs of the input box per axis (m/s²): the plan's
        model-consistent input at its largest plus the largest stationary input tightening of
        the settings."""
        return np.abs(self._u_star).max(axis=(0, 1)) + np.max([g.stationary_inp for g in self.ings], axis=0)

    def _fit_input_box(self, reference: Reference) -> str:
        """Set the input box (``a_max``) from the thrust and tilt limits at the plan's speeds,
        shaped by the tube MPC's need (after ``_grid``); a note says what it is."""
        speed, need = self.speed_bound_mps(reference), self.input_need_mps2()
        box = self._a_max = acceleration_box(self.law, speed, np.array(self.cfg.a_max_mps2), need)
        short = [f"{axis} {n:.2f}" for axis, n, b in zip("xyz", need, box) if n > b]
        return (f"input box {box[0]:.2f}/{box[1]:.2f}/{box[2]:.2f} m/s² (x/y/z) from the thrust and tilt limits "
                f"at speeds up to {speed.max():.2f} m/s"
                + (f"; the tube MPC needs more where it is wide ({', '.join(short)} m/s²)" if short else ""))

    def start(self, reference: Reference, p_est_m: np.ndarray, v_est_mps: np.ndarray,
              a_est_mps2: np.ndarray | None = None, u_prev_mps2: np.ndarray | None = None,
              setting: str | None = None, phase_s: float = 0.0, yaw_rad: float | None = None) -> list[str]:
        """As :meth:`ContractMPC.start`, then the input box fitted to the plan (a note says
        what it is) and the heading to hold (``yaw_rad``, ENU; None: keep the last)."""
        notes = super().start(reference, p_est_m, v_est_mps, a_est_mps2, u_prev_mps2, setting, phase_s)
        if yaw_rad is not None:
            self.yaw_rad = float(yaw_rad)
        return [self._fit_input_box(reference)] + notes

    def retarget(self, reference: Reference) -> None:
        super().retarget(reference)
        self._fit_input_box(reference)

    def setpoint(self, v_mps2: np.ndarray, velocity_mps: np.ndarray) -> AttitudeSetpoint:
        """The attitude setpoint for the commanded acceleration at the latest velocity."""
        return thrust_attitude(v_mps2, velocity_mps, self.yaw_rad, self.law)
