"""Closed-loop simulation of the onboard controller against a translational plant.

Two plants, both per ENU axis:

* :class:`DiscretePlant` — the controller's own nominal model, exactly discretised, with
  disturbances drawn from the box W: what the robust guarantee is stated for (tests).
* :class:`LagDragPlant` — a finer stand-in for the SITL vehicle's translational response:
  the acceleration follows the setpoint through a first-order lag (the attitude loop),
  linear drag, and Ornstein-Uhlenbeck wind, integrated exactly in 1 ms sub-steps; the new
  setpoint takes effect δ into the period (δ rounded to the sub-step).
* :class:`RigidBodyPlant` — the emulator's own vehicle (:mod:`sitl.vehicle.dynamics`: rigid
  body, rotors, PX4-like cascade) at 200 Hz under steady wind and gusts, driven by
  acceleration setpoints (as PX4's position controller takes them) or, with an attitude-level
  controller, by its thrust-attitude law at ``law_rate_hz`` from a noisy velocity.

The estimator is modelled by its contract: per frame a position error (Gaussian with the
contract's σ per axis, optionally truncated at ε), a velocity error, and a deadline miss
with a given probability (then the controller gets no estimate). Units: m, s, m/s².
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from onboard.control.fbl.quadrotor import FblQuadrotorMPC
from onboard.control.rampc import ContractMPC, Decision
from onboard.reference import Reference
from sitl.vehicle.dynamics import AIRFRAMES, CascadedController, Quadrotor, Setpoint


@dataclass
class EstimatorModel:
    """How estimates of a setting are drawn from its contract.

    Attributes:
        truncate: clip position errors at ±ε and velocity errors at the controller's bound
            (the robust guarantee's assumption); else Gaussian tails are kept.
        velocity_sigma_mps: σ of the velocity estimate's error (when not truncated).
        miss_rate: probability that a frame's estimate misses its deadline.
    """

    truncate: bool = True
    velocity_sigma_mps: float = 0.02
    miss_rate: float = 0.0


class _AxisPlant:
    """Per-axis state x (3, n): position, velocity[, acceleration]; the last input u_prev (3,)."""

    def _start(self, p: np.ndarray, v: np.ndarray, n: int) -> None:
        self.x = np.zeros((3, n))
        self.x[:, 0], self.x[:, 1] = p, v
        self.u_prev = np.zeros(3)

    @property
    def position(self) -> np.ndarray:
        return self.x[:, 0].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.x[:, 1].copy()

    @property
    def acceleration(self) -> np.ndarray:
        """The acceleration state, or the last input where the model has none."""
        return self.x[:, 2].copy() if self.x.shape[1] == 3 else self.u_prev.copy()


class DiscretePlant(_AxisPlant):
    """x_{k+1} = A x_k + B1 u_{k−q−1} + B2 u_{k−q} + w_k (the controller's model of the setting
    whose estimate was used, q its whole periods of delay), w uniform in the controller's box W."""

    def __init__(self, ctl: ContractMPC, rng: np.random.Generator, vertex_share: float = 0.3) -> None:
        self.ctl, self.rng, self.vertex_share = ctl, rng, vertex_share

    def reset(self, p: np.ndarray, v: np.ndarray) -> None:
        self._start(p, v, self.ctl.n)
        self.sent = np.zeros((3, int(self.ctl.periods.max()) + 2))  # inputs sent, oldest first

    def advance(self, u: np.ndarray, delay_s: float, push: np.ndarray | None = None) -> None:
        """One period with u sent, acting ``delay_s`` (the actuation delay) + θ later;
        ``push`` (3, n) adds an extra disturbance."""
        cfg = self.ctl.cfg
        g = next(i for i in self.ctl.ings if abs(cfg.actuation_delay_s(i.contract.delay_s) - delay_s) < 1e-12)
        w_half = np.abs(g.W_gen).sum(axis=2)[:, :self.ctl.n]  # (3, n)
        draw = self.rng.uniform(-1.0, 1.0, w_half.shape)
        vertices = self.rng.random(3) < self.vertex_share  # some steps at the worst corners
        draw[vertices] = np.sign(draw[vertices])
        self.sent = np.concatenate([self.sent[:, 1:], np.asarray(u, float)[:, None]], axis=1)
        axes, q = np.arange(3), g.periods
        self.x = self.ctl._advance(g, self.x, self.sent[axes, -q - 2], self.sent[axes, -q - 1]) + draw * w_half
        if push is not None:
            self.x += push
        self.u_prev = np.array(u, dtype=float)


class LagDragPlant(_AxisPlant):
    """Lagged acceleration with drag and OU wind, 1 ms exact sub-steps (see the module doc).

    Args:
        lag_s: attitude-loop lag τ, s. drag_per_s: linear drag, 1/s.
        wind_sigma_mps2: stationary σ of the wind acceleration per axis; wind_tau_s: its
            correlation time. substep_s: integration step.
    """

    def __init__(self, rng: np.random.Generator, lag_s: float = 0.05, drag_per_s: float = 0.1,
                 wind_sigma_mps2: tuple[float, float, float] = (0.08, 0.08, 0.04),
                 wind_tau_s: float = 1.0, substep_s: float = 0.001) -> None:
        self.rng, self.dt = rng, substep_s
        Ac = np.array([[0.0, 1.0, 0.0], [0.0, -drag_per_s, 1.0], [0.0, 0.0, -1.0 / lag_s]])
        Bc = np.array([0.0, 0.0, 1.0 / lag_s])
        Wc = np.array([0.0, 1.0, 0.0])
        M = np.zeros((5, 5))
        M[:3, :3], M[:3, 3], M[:3, 4] = Ac, Bc, Wc
        E = expm(M * substep_s)
        self.Ad, self.Bd, self.Wd = E[:3, :3], E[:3, 3], E[:3, 4]
        self.wind_sigma = np.array(wind_sigma_mps2)
        self.wind_decay = float(np.exp(-substep_s / wind_tau_s))

    def reset(self, p: np.ndarray, v: np.ndarray) -> None:
        self._start(p, v, 3)
        self.wind = self.rng.normal(0.0, self.wind_sigma)

    def advance(self, u: np.ndarray, delay_s: float, period_s: float) -> None:
        steps = int(round(period_s / self.dt))
        switch = int(round(delay_s / self.dt))
        kick = np.sqrt(1.0 - self.wind_decay ** 2) * self.wind_sigma
        for i in range(steps):
            cmd = self.u_prev if i < switch else u
            self.x = (self.Ad @ self.x.T + np.outer(self.Bd, cmd) + np.outer(self.Wd, self.wind)).T
            self.wind = self.wind_decay * self.wind + kick * self.rng.standard_normal(3)
        self.u_prev = np.array(u, dtype=float)


class RigidBodyPlant:
    """The emulator's quadrotor in process (see the module docstring).

    Args:
        rng: the gusts' and the law's velocity noise's generator.
        airframe: a key of :data:`sitl.vehicle.dynamics.AIRFRAMES`.
        law: an attitude-level controller (its ``setpoint``, re-evaluated at ``law_rate_hz``
            with the velocity plus uniform noise of ``velocity_noise_mps``); None:
            acceleration setpoints.
        wind_mps: steady wind (ENU); gust_sigma_mps: σ of a first-order Gauss–Markov gust
            (``gust_tau_s``) on each axis, as the emulator's.
    """

    PHYSICS_DT_S = 0.005

    def __init__(self, rng: np.random.Generator, airframe: str = "default", law: FblQuadrotorMPC | None = None,
                 law_rate_hz: float = 100.0, wind_mps: tuple[float, float, float] = (0.2, 0.0, 0.0),
                 gust_sigma_mps: float = 0.1, gust_tau_s: float = 2.0, velocity_noise_mps: float = 0.01) -> None:
        self.rng, self.body, self.gains = rng, *AIRFRAMES[airframe]
        self.law, self.law_every = law, max(1, int(round(1.0 / (law_rate_hz * self.PHYSICS_DT_S))))
        self.wind, self.gust_sigma, self.velocity_noise = np.array(wind_mps, float), gust_sigma_mps, velocity_noise_mps
        self.gust_decay = float(np.exp(-self.PHYSICS_DT_S / gust_tau_s))

    @property
    def hover_thrust(self) -> float:
        """The airframe's hover thrust fraction (its MPC_THR_HOVER)."""
        return Quadrotor(self.body).hover_thrust

    def reset(self, p: np.ndarray, v: np.ndarray) -> None:
        """At ``p``, airborne, after a second of position hold (the loops settled); ``v`` is ignored."""
        self.quad = Quadrotor(self.body, p0=np.asarray(p, float).copy())
        self.quad.on_ground = False
        self.inner = CascadedController(self.quad, self.gains)
        self.gust = np.zeros(3)
        hold = Setpoint(position=np.asarray(p, float).copy(), velocity=np.zeros(3))
        for _ in range(int(1.0 / self.PHYSICS_DT_S)):
            self._step(hold)
        self.u_prev, self.sp = np.zeros(3), hold

    def _step(self, sp: Setpoint) -> None:
        kick = np.sqrt(1.0 - self.gust_decay ** 2) * self.gust_sigma
        self.gust = self.gust_decay * self.gust + kick * self.rng.standard_normal(3)
        self.quad.wind = self.wind + self.gust
        self.quad.step(self.PHYSICS_DT_S, self.inner.rotor_commands(sp, self.PHYSICS_DT_S))

    @property
    def position(self) -> np.ndarray:
        return self.quad.p.copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.quad.v.copy()

    @property
    def acceleration(self) -> np.ndarray:
        return self.quad.accel.copy()

    def _setpoint(self, u: np.ndarray) -> Setpoint:
        if self.law is None:
            return Setpoint(acceleration=np.asarray(u, float), yaw=0.0)
        noise = self.rng.uniform(-1.0, 1.0, 3) * self.velocity_noise
        att = self.law.setpoint(u, self.quad.v + noise)
        return Setpoint(attitude=att.R_enu_flu, thrust=att.thrust)

    def advance(self, u: np.ndarray, delay_s: float, period_s: float) -> None:
        """One period: the previous setpoint until δ, then ``u``'s (the law's at its rate)."""
        switch = int(round(delay_s / self.PHYSICS_DT_S))
        for i in range(int(round(period_s / self.PHYSICS_DT_S))):
            if i == switch or (self.law is not None and i > switch and (i - switch) % self.law_every == 0):
                self.sp = self._setpoint(u)
            self._step(self.sp)
        self.u_prev = np.array(u, dtype=float)


@dataclass
class ClosedLoopResult:
    """A simulated flight: true positions at the frame times and the controller's choices."""

    t_s: np.ndarray  # (K,)
    p_true_m: np.ndarray  # (K, 3)
    p_ref_m: np.ndarray  # (K, 3)
    tube_m: np.ndarray  # (K,)
    settings: list[str]
    decisions: list[Decision]
    energy_j: float  # Σ power × CPU time per frame, J (NaN if the table has no power)
    cpu_s: float  # Σ CPU time per frame, s: the energy proxy
    events: Counter = field(default_factory=Counter)

    @property
    def tracking_cost_m2(self) -> float:
        """J: mean squared position error ‖p − r‖² over the frames, m²."""
        return float(np.mean(np.sum((self.p_true_m - self.p_ref_m) ** 2, axis=1)))

    @property
    def tube_violation_m(self) -> float:
        """Largest ‖p − r‖∞ − tube over the frames (≤ 0: never left the tube)."""
        return float(np.max(np.abs(self.p_true_m - self.p_ref_m).max(axis=1) - self.tube_m))

    @property
    def setting_share(self) -> dict[str, float]:
        counts = Counter(self.settings)
        return {k: v / len(self.settings) for k, v in counts.items()}

    @property
    def decision_s(self) -> np.ndarray:
        return np.array([d.solve_s for d in self.decisions if d.costs])

    @property
    def fallbacks(self) -> int:
        return sum(1 for d in self.decisions if d.fallback)


def simulate(ctl: ContractMPC, reference: Reference, plant, rng: np.random.Generator,
             estimator: EstimatorModel | None = None, steps: int | None = None,
             pushes: dict[int, np.ndarray] | None = None) -> ClosedLoopResult:
    """Fly ``reference`` with ``ctl`` on ``plant`` from the reference's start at rest.

    ``pushes`` maps a frame index to an extra state disturbance (3, n) added after that
    period (DiscretePlant) — a disturbance outside W.
    """
    estimator = estimator or EstimatorModel()
    h = ctl.cfg.period_s
    steps = steps if steps is not None else int(np.ceil(reference.duration_s / h)) + 1
    p0, _, _, _ = reference.at(np.array([0.0]))
    plant.reset(p0[0], np.zeros(3))
    ctl.start(reference, p0[0], np.zeros(3))
    ts, p_true, settings, decisions = [], [], [], []
    energy = cpu = 0.0
    events: Counter = Counter()
    v_bound = ctl.cfg.velocity_error_mps
    for k in range(steps):
        t = k * h
        g = ctl.ings[ctl.sigma]
        c = g.contract
        ts.append(t)
        p_true.append(plant.position)
        settings.append(c.setting)
        energy += (c.power_w if c.power_w is not None else np.nan) * c.cpu_s_per_frame
        cpu += c.cpu_s_per_frame
        if rng.random() < estimator.miss_rate:
            p_est = v_est = None
        else:
            e_p = rng.normal(0.0, np.asarray(c.sigma_m))
            e_v = rng.normal(0.0, estimator.velocity_sigma_mps, 3)
            if estimator.truncate:
                e_p = np.clip(e_p, -c.error_m, c.error_m)
                e_v = np.clip(e_v, -v_bound, v_bound)
            p_est, v_est = plant.position + e_p, plant.velocity + e_v
        a_est = None
        if ctl.n == 3 and p_est is not None:  # the lag model also needs the acceleration
            bound = ctl.cfg.accel_error_mps2
            e_a = rng.normal(0.0, bound / 1.645, 3)
            a_est = plant.acceleration + (np.clip(e_a, -bound, bound) if estimator.truncate else e_a)
        d = ctl.step(t, p_est, v_est, a_est)
        decisions.append(d)
        for e in d.events:
            events[e.split(":")[0].split(" (")[0]] += 1  # the kind, without its numbers
        if isinstance(plant, DiscretePlant):
            plant.advance(d.u_mps2, ctl.cfg.actuation_delay_s(d.delay_s), None if pushes is None else pushes.get(k))
        else:
            plant.advance(d.u_mps2, ctl.cfg.actuation_delay_s(d.delay_s), h)
    t_arr = np.array(ts)
    p_ref, _, _, tube = reference.at(t_arr)
    return ClosedLoopResult(t_arr, np.array(p_true), p_ref, tube, settings, decisions, energy, cpu, events)
