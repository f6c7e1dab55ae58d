"""Calibration flights of the emulated vehicle's dynamics, in process (no MAVLink, no clock):
the rigid body and PX4-like cascade of :mod:`sitl.vehicle.dynamics` at 200 Hz, driven in
offboard acceleration mode at the control period as the onboard service drives it, logged
for :mod:`profiling.identify`; and the emulator's configured truth to compare with.

Frame ENU, metres, seconds.
"""

from __future__ import annotations

import numpy as np

from profiling.identify import FlightLog
from sitl.vehicle.dynamics import AIRFRAMES, CascadedController, Quadrotor, Setpoint

PHYSICS_RATE_HZ = 200.0


def smooth_excitation(rng: np.random.Generator, steps: int, hold: int = 10, gain: float = 0.3,
                      level_mps2: float = 1.2) -> np.ndarray:
    """(steps, 3) setpoint offsets: random levels held ``hold`` periods, low-pass filtered
    (an MPC's setpoints are smooth; W depends on how abruptly the setpoints move)."""
    levels = np.repeat(rng.uniform(-level_mps2, level_mps2, (steps // hold + 1, 3)), hold, axis=0)[:steps]
    out = np.zeros_like(levels)
    for k in range(1, steps):
        out[k] = out[k - 1] + gain * (levels[k] - out[k - 1])
    return out


def emulator_log(seconds: float = 30.0, seed: int = 0, period_s: float = 0.05, airframe: str = "default") -> FlightLog:
    """A calibration flight near hover at 1 m: acceleration setpoints every ``period_s`` (a
    smooth excitation with a weak pull back to the start), the true velocity at 200 Hz, on one
    of :data:`sitl.vehicle.dynamics.AIRFRAMES`."""
    rng = np.random.default_rng(seed)
    home = np.array([0.0, 0.0, 1.0])
    body, gains = AIRFRAMES[airframe]
    quad = Quadrotor(body, p0=home.copy())
    ctl = CascadedController(quad, gains)
    dt = 1.0 / PHYSICS_RATE_HZ
    t_cmd = np.arange(0.0, seconds, period_s)
    levels = smooth_excitation(rng, len(t_cmd))
    t_state, v, u_cmd = [], [], []
    for k, tk in enumerate(t_cmd):
        u = levels[k] - 0.8 * quad.v - 0.3 * (quad.p - home)
        u_cmd.append(u)
        for i in range(int(round(period_s / dt))):
            quad.step(dt, ctl.rotor_commands(Setpoint(acceleration=u, yaw=0.0), dt))
            t_state.append(tk + (i + 1) * dt)
            v.append(quad.v.copy())
    return FlightLog(t_cmd, np.array(u_cmd), np.array(t_state), np.array(v), f"emulator (in process, seed {seed})")


def emulator_truth(airframe: str = "default") -> dict[str, dict[str, float]]:
    """What the identified parameters should be, per axis, from the airframe's configuration:
    the drag; horizontally, dead time + lag = the attitude loop's time constant 1/att;
    vertically, dead time + lag = the motor lag less half a physics step (the rotor speed is
    updated before the step's acceleration is taken)."""
    p, g = AIRFRAMES[airframe]
    horizontal = {"drag_per_s": p.drag_per_s, "delay_s": 1.0 / g.att}
    return {"x": dict(horizontal), "y": dict(horizontal),
            "z": {"drag_per_s": p.drag_per_s, "delay_s": p.motor_tau_s - 0.5 / PHYSICS_RATE_HZ}}
