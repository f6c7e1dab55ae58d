"""Identification of the translational response and W: recovered from logs of a known model
and of the emulated vehicle's own dynamics; bad logs named."""

import json

import numpy as np
import pytest
from scipy.linalg import expm

from profiling.identify import FlightLog, IdentifyError, fit_axis, identify, read_logs, read_ulog_flight
from sitl.calibration import emulator_log, emulator_truth, smooth_excitation
from sitl.vehicle.dynamics import AIRFRAMES
from tests.data import ULOG, data
from wire.vehicle_model import VehicleModel, VehicleModelError, read_vehicle_model



def _model_log(theta, tau, c, seconds=40.0, seed=0, noise=0.002):
    """A log of v̇ = a − c v, ȧ = (u(t − θ) − a)/τ integrated exactly at 1 ms, with wind."""
    rng = np.random.default_rng(seed)
    h, dt = 0.05, 0.001
    t_cmd = np.arange(0.0, seconds, h)
    u_cmd = smooth_excitation(rng, len(t_cmd))
    Ac = np.zeros((6, 6))
    for ax in range(3):
        Ac[2 * ax:2 * ax + 2, 2 * ax:2 * ax + 2] = [[-c[ax], 1.0], [0.0, -1.0 / tau[ax]]]
    E = expm(Ac * dt)
    x = np.zeros(6)
    t_state, v = [], []
    wind = np.zeros(3)
    for i, ti in enumerate(np.arange(0.0, seconds, dt)):
        u = np.array([u_cmd[max(0, int(np.floor((ti - theta[a]) / h + 1e-9))), a] if ti >= theta[a] else 0.0
                      for a in range(3)])
        wind = 0.999 * wind + rng.normal(0, 0.002, 3)
        x = E @ x + dt * np.ravel([[wind[a], u[a] / tau[a]] for a in range(3)])
        if i % 10 == 0:
            t_state.append(ti)
            v.append(x[0::2] + rng.normal(0, noise, 3))
    return FlightLog(t_cmd, u_cmd, np.array(t_state), np.array(v), f"model seed {seed}")


def test_recovers_a_known_model_within_ten_percent():
    theta, tau, c = (0.02, 0.02, 0.005), (0.12, 0.10, 0.03), (0.25, 0.3, 0.2)
    model = identify([_model_log(theta, tau, c, seed=s) for s in range(2)])
    for i, name in enumerate("xyz"):
        fit = model.axes[name]
        assert fit.lag_s == pytest.approx(tau[i], rel=0.1), name
        assert fit.drag_per_s == pytest.approx(c[i], rel=0.1), name
        assert abs(fit.dead_time_s - theta[i]) <= 0.0051, name  # the 2.5 ms grid, two steps
        assert fit.r2 > 0.95 and fit.w_mps2 <= fit.residual_max_mps2  # R² short of 1 by the velocity noise


@pytest.mark.parametrize("airframe", list(AIRFRAMES))
def test_recovers_the_emulators_dynamics_within_ten_percent(airframe):
    """Against the airframe's configured truth (:func:`sitl.calibration.emulator_truth`): the
    drag, and the sum of dead time and lag (the attitude loop's time constant horizontally,
    the motor lag vertically), with the dead time searched as far as the vehicle fidelity
    benchmark searches it (the sih airframe's is about two control periods)."""
    logs = [emulator_log(seed=s, airframe=airframe) for s in range(2)]
    for axis, (name, truth) in enumerate(emulator_truth(airframe).items()):
        a = fit_axis(logs, axis, max_dead_time_s=0.15)
        assert a.drag_per_s == pytest.approx(truth["drag_per_s"], rel=0.1), name
        assert a.dead_time_s + a.lag_s == pytest.approx(truth["delay_s"], rel=0.1), name


def test_model_file_round_trips_and_bad_files_are_named(tmp_path):
    model = identify([_model_log((0.0,) * 3, (0.1,) * 3, (0.2,) * 3, seconds=20)])
    model.write(tmp_path / "m.json")
    assert read_vehicle_model(tmp_path / "m.json") == model
    doc = json.loads((tmp_path / "m.json").read_text())
    doc["axes"]["y"]["lag_s"] = 0.0
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(VehicleModelError, match="lag_s must be positive on every axis or zero"):
        read_vehicle_model(tmp_path / "bad.json")
    doc["axes"].pop("z")
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(VehicleModelError, match="bad.json: .*axes must be exactly"):
        read_vehicle_model(tmp_path / "bad.json")
    with pytest.raises(VehicleModelError, match="no such vehicle model"):
        read_vehicle_model(tmp_path / "none.json")
    assert isinstance(model, VehicleModel)


def test_bad_logs_are_named(tmp_path):
    flat = _model_log((0.0,) * 3, (0.1,) * 3, (0.2,) * 3, seconds=10)
    flat.u_mps2[:] = 0.0
    with pytest.raises(IdentifyError, match="axis x: the setpoints barely move"):
        fit_axis([flat], 0)
    short = _model_log((0.0,) * 3, (0.1,) * 3, (0.2,) * 3, seconds=1.5)
    with pytest.raises(IdentifyError, match="fewer than 20 control periods"):
        fit_axis([short], 0)
    (tmp_path / "s.jsonl").write_text('{"t": 1.0}\n')
    (tmp_path / "v.csv").write_text("t_unix,x\n1,2\n")
    with pytest.raises(IdentifyError, match="s.jsonl: not an onboard log with t and u"):
        read_logs([f"{tmp_path / 's.jsonl'}:{tmp_path / 'v.csv'}"])
    with pytest.raises(IdentifyError, match="not a SITL flight's output folder"):
        read_logs([str(tmp_path)])
    with pytest.raises(IdentifyError, match="expected a SITL output folder, a .ulg file"):
        read_logs(["nothing-here"])


def test_a_ulog_without_acceleration_setpoints_is_named():
    with pytest.raises(IdentifyError, match="no acceleration setpoints"):
        read_ulog_flight(data(ULOG))  # a real VTOL landing: velocities, no acceleration setpoints
