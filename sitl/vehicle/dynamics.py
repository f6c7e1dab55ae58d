"""A rigid-body quadrotor with rotor dynamics, and a PX4-like cascaded controller.

Frames: world ENU, body FLU, metres, seconds, radians. State: position p, velocity v,
attitude R (body → world), body rates ω, rotor speeds Ω (rad/s, first-order lag τ_m).
Forces: thrust Σ k_f Ω² along body z, gravity, linear drag against the air velocity
(wind); torques from the X mixer (arm l, yaw from k_m Ω²) and gyroscopic ω × Jω.

Controller (the structure of PX4's multicopter stack): position P → velocity PI → an
acceleration setpoint (plus feed-forward), limited → a thrust vector and a desired
attitude with the setpoint yaw → attitude P (quaternion error) → body-rate P → torques →
mixer → rotor commands, saturated. An attitude setpoint (SET_ATTITUDE_TARGET) enters at
the attitude loop. Defaults are a 1.5 kg, 0.46 m quadrotor with a thrust-to-weight ratio of
about 8 and stiff loops; :data:`AIRFRAMES` names them and PX4 SIH's quadrotor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from onboard.vehicle.frames import attitude_with_thrust_axis

G = 9.81


@dataclass
class QuadParams:
    mass_kg: float = 1.5
    inertia: tuple[float, float, float] = (0.029, 0.029, 0.055)
    arm_m: float = 0.23
    k_f: float = 8.5e-6  # N/(rad/s)²
    k_m: float = 1.4e-7  # N·m/(rad/s)²
    motor_tau_s: float = 0.03
    omega_max: float = 1900.0
    drag_per_s: float = 0.25  # linear drag per unit mass


@dataclass
class Gains:
    pos: float = 1.0  # 1/s
    vel_p: float = 2.2
    vel_i: float = 0.4
    vel_p_z: float | None = None  # vertical velocity gains (None: vel_p, vel_i)
    vel_i_z: float | None = None
    att: float = 7.0  # 1/s, roll and pitch
    att_yaw: float = 2.5  # 1/s
    # rate loops well above the attitude loop (≈ 20 rad/s roll/pitch, ≈ 6 rad/s yaw with the
    # default inertia), as in PX4's cascade; slower rate loops make the cascade ring
    rate: tuple[float, float, float] = (0.6, 0.6, 0.35)  # N·m per rad/s
    a_max_xy: float = 5.0  # m/s², PX4 MPC_ACC_HOR_MAX
    a_max_up: float = 4.0
    a_max_down: float = 3.0
    tilt_max_rad: float = 0.6
    v_max_xy: float = 12.0
    v_max_z: float = 3.0


AIRFRAMES: dict[str, tuple[QuadParams, Gains]] = {
    "default": (QuadParams(), Gains()),
    # PX4 SIH's quadrotor (SIH_MASS, SIH_IXX/IYY/IZZ, SIH_L_ROLL = arm/√2, SIH_T_MAX 5 N and
    # SIH_Q_MAX 0.1 N·m per rotor at Ω_max, SIH_KDV / SIH_MASS, SIH_T_TAU) under PX4's default
    # gains (MPC_XY_P, MPC_XY_VEL_P/I_ACC, MPC_Z_VEL_P/I_ACC, MC_ROLL_P, MC_YAW_P,
    # MPC_TILTMAX_AIR); MC_ROLLRATE_P 0.15 per rad/s of PX4's normalised torque, which on this
    # airframe is 2 N·m (each rotor ±half of SIH_T_MAX on a 0.2 m arm). PX4's rate D and I
    # terms and its yaw-rate loop are not modelled (yaw: a stable 0.1 N·m per rad/s).
    "sih": (QuadParams(mass_kg=1.0, inertia=(0.025, 0.025, 0.03), arm_m=0.2 * 2 ** 0.5, k_f=5e-6, k_m=1e-7,
                       motor_tau_s=0.05, omega_max=1000.0, drag_per_s=1.0),
            Gains(pos=0.95, vel_p=1.8, vel_i=0.4, vel_p_z=4.0, vel_i_z=2.0, att=4.0, att_yaw=2.8,
                  rate=(0.3, 0.3, 0.1), tilt_max_rad=0.785)),
}
"""Airframes the emulator flies (``VehicleConfig.airframe``): rigid body and cascade gains."""


@dataclass
class Setpoint:
    """What the vehicle is asked to track (NaN: not given). ENU, yaw in radians from east."""

    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    acceleration: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    yaw: float = float("nan")
    yaw_rate: float = float("nan")
    attitude: np.ndarray | None = None  # body → world (3, 3): attitude control
    thrust: float = float("nan")  # 0..1 of the maximum collective thrust (attitude control)
    idle: bool = False  # rotors at idle (on the ground, disarmed)


class Quadrotor:
    """The rigid body (see the module docstring)."""

    def __init__(self, params: QuadParams | None = None, p0: np.ndarray | None = None) -> None:
        self.P = params or QuadParams()
        self.J = np.diag(self.P.inertia)
        self.J_inv = np.linalg.inv(self.J)
        self.p = np.zeros(3) if p0 is None else np.array(p0, float)
        self.v = np.zeros(3)
        self.R = np.eye(3)
        self.w = np.zeros(3)
        self.omega = np.zeros(4)
        self.wind = np.zeros(3)
        l, kf, km = self.P.arm_m / np.sqrt(2), self.P.k_f, self.P.k_m
        # rotors: front-right (CCW), rear-left (CCW), front-left (CW), rear-right (CW); FLU
        self.mix = np.array([[kf, kf, kf, kf],
                             [-l * kf, l * kf, l * kf, -l * kf],  # roll: left rotors up → +x torque
                             [-l * kf, l * kf, -l * kf, l * kf],  # pitch: rear rotors up → +y torque
                             [km, km, -km, -km]])
        self.mix_inv = np.linalg.inv(self.mix)
        self.accel = np.zeros(3)
        self.on_ground = True
        self._lag_key, self._lag_k = (None, None), float("nan")

    @property
    def max_thrust_n(self) -> float:
        return 4 * self.P.k_f * self.P.omega_max ** 2

    @property
    def hover_thrust(self) -> float:
        """The fraction of the maximum thrust that hovers (what PX4 calls MPC_THR_HOVER)."""
        return self.P.mass_kg * G / self.max_thrust_n

    def step(self, dt: float, omega_cmd: np.ndarray) -> None:
        """Advance dt seconds with rotor-speed commands (4,) rad/s."""
        P = self.P
        if (dt, P.motor_tau_s) != self._lag_key:  # the motor lag's factor, for this step
            self._lag_key, self._lag_k = (dt, P.motor_tau_s), 1.0 - math.exp(-dt / P.motor_tau_s)
        omega_cmd = np.minimum(np.maximum(omega_cmd, 0.0), P.omega_max)
        self.omega += (omega_cmd - self.omega) * self._lag_k
        f = self.mix @ (self.omega * self.omega)  # thrust, τx, τy, τz
        a = self.R[:, 2] * (f[0] / P.mass_kg) - P.drag_per_s * (self.v - self.wind)
        a[2] -= G
        if self.on_ground and a[2] <= 0:
            a[:] = 0.0
            self.v[:] = 0.0
            self.w[:] = 0.0
        else:
            self.on_ground = False
        self.accel = a
        self.v += a * dt
        self.p += self.v * dt
        if self.p[2] <= 0.0 and not self.on_ground:  # touchdown
            self.p[2] = 0.0
            if self.v[2] < 0:
                self.v[:] = 0.0
            self.on_ground = True
            self.w[:] = 0.0
            self.R = _level(self.R)
        if not self.on_ground:
            dw = self.J_inv @ (f[1:] - _cross(self.w, self.J @ self.w))
            self.w += dw * dt
            self.R = self.R @ _exp_so3(self.w * dt)


def _exp_so3(phi: np.ndarray) -> np.ndarray:
    x, y, z = phi.tolist()
    angle = math.sqrt(x * x + y * y + z * z)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    if angle < 1e-9:
        return _EYE3 + K
    K /= angle
    return _EYE3 + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


_EYE3 = np.eye(3)


def _level(R: np.ndarray) -> np.ndarray:
    """The attitude with the same heading, level."""
    yaw = np.arctan2(R[1, 0], R[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


class CascadedController:
    """PX4-like position/velocity/attitude/rate cascade producing rotor commands."""

    def __init__(self, quad: Quadrotor, gains: Gains | None = None) -> None:
        self.q, self.g = quad, gains or Gains()
        g = self.g
        self._vel_p = (g.vel_p, g.vel_p, g.vel_p if g.vel_p_z is None else g.vel_p_z)
        self._vel_i = (g.vel_i, g.vel_i, g.vel_i if g.vel_i_z is None else g.vel_i_z)
        self._att_gain = -0.5 * np.array([g.att, g.att, g.att_yaw])
        self._rate_gain = np.array(g.rate)
        self.v_int = np.zeros(3)

    def reset(self) -> None:
        self.v_int[:] = 0.0

    def acceleration_for(self, sp: Setpoint, dt: float) -> np.ndarray:
        """The acceleration (ENU m/s², (3,)) the position and velocity loops ask for: per axis,
        a velocity setpoint from the given velocity and the position error, tracked by a PI loop,
        plus the given acceleration (each NaN: not given), within the speed and acceleration
        limits. Scalar arithmetic: this runs every physics step."""
        q, g = self.q, self.g
        v_sp, controlled = [0.0, 0.0, 0.0], [False, False, False]
        for i, (p_sp, vel_sp, p) in enumerate(zip(sp.position.tolist(), sp.velocity.tolist(), q.p.tolist())):
            if vel_sp == vel_sp:  # not NaN
                v_sp[i], controlled[i] = vel_sp, True
            if p_sp == p_sp:
                v_sp[i] += g.pos * (p_sp - p)
                controlled[i] = True
        v_sp[0], v_sp[1] = _limit_norm_xy(v_sp[0], v_sp[1], g.v_max_xy)
        v_sp[2] = min(max(v_sp[2], -g.v_max_z), g.v_max_z)
        a = [0.0, 0.0, 0.0]
        v_int = self.v_int
        for i, (v, a_sp) in enumerate(zip(q.v.tolist(), sp.acceleration.tolist())):
            err = v_sp[i] - v if controlled[i] else 0.0
            v_int[i] = min(max(v_int[i] + err * dt, -2.0), 2.0)
            if controlled[i]:
                a[i] = self._vel_p[i] * err + self._vel_i[i] * v_int[i]
            if a_sp == a_sp:
                a[i] += a_sp
        a[0], a[1] = _limit_norm_xy(a[0], a[1], g.a_max_xy)
        a[2] = min(max(a[2], -g.a_max_down), g.a_max_up)
        return np.array(a)

    def rotor_commands(self, sp: Setpoint, dt: float) -> np.ndarray:
        q, g = self.q, self.g
        if sp.idle:
            self.reset()
            return np.zeros(4)
        if sp.attitude is not None:
            R_d = sp.attitude
            thrust = min(max(float(sp.thrust), 0.0), 1.0) * q.max_thrust_n
        else:
            m = q.P.mass_kg
            fx, fy, fz = (m * self.acceleration_for(sp, dt)).tolist()
            fz += m * G
            # the thrust axis z_b (tilt limited: keep altitude authority), heading x_c, y_b = z_b × x_c
            n = max(math.sqrt(fx * fx + fy * fy + fz * fz), 1e-6)
            zx, zy, zz = fx / n, fy / n, fz / n
            if math.acos(min(max(zz, -1.0), 1.0)) > g.tilt_max_rad:
                h = max(math.hypot(zx, zy), 1e-9)
                s_t = math.sin(g.tilt_max_rad)
                zx, zy, zz = zx / h * s_t, zy / h * s_t, math.cos(g.tilt_max_rad)
            R_d = attitude_with_thrust_axis(zx, zy, zz, sp.yaw if math.isfinite(sp.yaw) else yaw_of(q.R))
            r = q.R[:, 2]
            thrust = min(max(fx * r[0] + fy * r[1] + fz * r[2], 0.0), q.max_thrust_n)
        E = R_d.T @ q.R
        E = E - E.T  # R_dᵀR − RᵀR_d
        w_sp = self._att_gain * np.array([E[2, 1], E[0, 2], E[1, 0]])  # −k · ½ vee(E)
        if math.isfinite(sp.yaw_rate):
            w_sp[2] = sp.yaw_rate
        tau = self._rate_gain * (w_sp - q.w) + _cross(q.w, q.J @ q.w)
        omega_sq = q.mix_inv @ np.array([thrust, tau[0], tau[1], tau[2]])
        return np.sqrt(np.maximum(omega_sq, 0.0))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors (np.cross costs 40 µs of axis handling at 400 Hz, this 2 µs)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _limit_norm_xy(x: float, y: float, limit: float) -> tuple[float, float]:
    """(x, y) scaled down to a norm of at most ``limit``."""
    n = math.hypot(x, y)
    return (x, y) if n <= limit else (x * limit / n, y * limit / n)
