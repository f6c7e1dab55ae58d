"""FBL-RMPC for the quadrotor: the thrust-attitude law, its input box, and the controller
flying the emulator's rigid body through attitude setpoints inside its tube."""

import math

import numpy as np
import pytest
from pydantic import ValidationError

from onboard.control.fbl.quadrotor import (G, AttitudeConfig, FblQuadrotorMPC, acceleration_box, acceleration_of,
                                           box_fits, thrust_attitude)
from onboard.vehicle.frames import euler_zyx_deg, rotation_enu_flu_to_ned_frd


@pytest.fixture()
def law():
    return AttitudeConfig(drag_per_s=(0.2, 0.3, 0.25)).law(hover_thrust=0.45, model_bias_mps2=(0.05, -0.02, 0.1))


def test_the_law_gives_the_commanded_acceleration(law):
    rng = np.random.default_rng(3)
    for _ in range(200):
        v, vel, yaw = rng.uniform(-2, 2, 3), rng.uniform(-1.5, 1.5, 3), rng.uniform(-math.pi, math.pi)
        sp = thrust_attitude(v, vel, yaw, law)
        assert not sp.limited
        R = sp.R_enu_flu
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(acceleration_of(R, sp.thrust, vel, law), v, atol=1e-9)
        # the heading (PX4's convention): the body y axis ⟂ the heading's direction, x along it
        heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        assert abs(R[:, 1] @ heading) < 1e-12 and R[:, 0] @ heading > 0


def test_an_unknown_velocity_compensates_no_drag(law):
    sp = thrust_attitude(np.array([1.0, 0.0, 0.0]), np.array([np.nan, 0.0, np.inf]), 0.0, law)
    assert np.all(np.isfinite(sp.R_enu_flu)) and np.isfinite(sp.thrust)
    assert np.allclose(acceleration_of(sp.R_enu_flu, sp.thrust, np.zeros(3), law), [1.0, 0.0, 0.0])


def test_the_law_never_commands_beyond_its_limits(law):
    for v in ([30.0, 0.0, 0.0], [0.0, 0.0, -20.0], [0.0, 0.0, 40.0], [8.0, -8.0, 8.0]):
        sp = thrust_attitude(np.array(v), np.zeros(3), 0.0, law)
        assert sp.limited
        tilt = math.acos(sp.R_enu_flu[2, 2])
        assert tilt <= law.tilt_max_rad + 1e-9
        assert sp.thrust <= law.thrust_max + 1e-9
        assert sp.thrust * G / law.hover_thrust * sp.R_enu_flu[2, 2] >= law.min_lift_g * G - 1e-9


def test_the_attitude_reaches_mavsdk_as_the_angles_it_means():
    law = AttitudeConfig().law(0.5)
    # pitch forward toward east (ENU +x), heading east: in NED, yaw 90°, pitch down (negative)
    sp = thrust_attitude(np.array([2.0, 0.0, 0.0]), np.zeros(3), 0.0, law)
    roll, pitch, yaw = euler_zyx_deg(rotation_enu_flu_to_ned_frd(sp.R_enu_flu))
    assert abs(roll) < 1e-6 and math.isclose(yaw, 90.0, abs_tol=1e-6)
    assert math.isclose(pitch, -math.degrees(math.atan2(2.0, G)), abs_tol=1e-6)
    # roll right (toward south, ENU −y) with heading east
    sp = thrust_attitude(np.array([0.0, -2.0, 0.0]), np.zeros(3), 0.0, law)
    roll, pitch, yaw = euler_zyx_deg(rotation_enu_flu_to_ned_frd(sp.R_enu_flu))
    assert math.isclose(roll, math.degrees(math.atan2(2.0, G)), abs_tol=1e-6) and abs(pitch) < 1e-6


def test_the_input_box_is_met_everywhere_and_is_the_largest(law):
    rng = np.random.default_rng(5)
    speed, want = np.array([1.5, 1.5, 1.0]), np.array([9.0, 9.0, 6.0])
    box = acceleration_box(law, speed, want, need_mps2=np.array([3.0, 3.0, 2.0]))
    assert np.all(box > 0) and np.all(box <= want)
    assert not box_fits(law, box * 1.01, speed)
    assert np.allclose(box / box[0], [1.0, 1.0, 2.0 / 3.0], atol=1e-3)  # shaped as the need
    corners = np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T
    samples = np.vstack([corners, rng.uniform(-1, 1, (2000, 3))])
    for s in samples:
        for vel in (speed * rng.choice([-1, 1], 3), rng.uniform(-speed, speed)):
            assert not thrust_attitude(s * box, vel, 0.3, law).limited
    # a box that fits is kept as wanted
    assert np.allclose(acceleration_box(law, speed, np.array([1.0, 1.0, 1.0])), 1.0)


def test_limits_that_leave_no_box_are_named():
    law = AttitudeConfig(drag_per_s=(3.0, 3.0, 3.0), tilt_max_deg=10).law(0.5)
    with pytest.raises(ValueError, match="leave no acceleration at speeds up to 2.00 m/s"):
        acceleration_box(law, np.full(3, 2.0), np.full(3, 3.0))


def test_attitude_config_errors_name_the_field():
    with pytest.raises(ValueError, match="hover thrust must be in"):
        AttitudeConfig().law(None)
    with pytest.raises(ValidationError, match="hover_thrust"):
        AttitudeConfig(hover_thrust=0.95)
    with pytest.raises(ValidationError, match="drag_per_s"):
        AttitudeConfig(drag_per_s=(-0.1, 0.0, 0.0))


def test_fbl_rmpc_flies_the_rigid_body_inside_its_tube():
    """The controller with the emulator's model identified through the law, on the
    emulator's rigid body and attitude loop at 200 Hz in process (steady wind and gusts):
    attitude setpoints at 100 Hz (the MPC's v held over its 50 ms period, the law
    re-evaluated at a noisy velocity), estimates with errors within the chosen setting's
    contract: the true position stays inside the tube, the tube MPC decides (no fallback),
    its commands stay in the input box, and it moves to a finer setting where the tube narrows."""
    from sitl.closed_loop import RigidBodyPlant, simulate
    from sitl.harness import VO_CONTRACTS, flight_attitude, flight_contract_table, flight_controller_config
    from sitl.references import hourglass

    rng = np.random.default_rng(11)
    plant = RigidBodyPlant(rng)
    ctl = FblQuadrotorMPC(flight_contract_table(str(VO_CONTRACTS)), flight_controller_config(controller="fbl-rmpc"),
                          flight_attitude(), plant.hover_thrust)
    plant.law = ctl
    result = simulate(ctl, hourglass(laps=1, waist_m=0.075), plant, rng)  # the waist: just above its need
    assert result.tube_violation_m <= 0.0, f"left the tube by {result.tube_violation_m:.4f} m"
    assert result.fallbacks == 0, result.events
    assert all(np.all(np.abs(d.u_mps2) <= ctl.input_box_mps2 + 1e-6) for d in result.decisions)
    assert {"50", "100"} <= set(result.setting_share), result.setting_share  # a finer one at the waist
