"""The emulated PX4 vehicle driven through real MAVSDK over loopback UDP, via the vehicle link."""

import asyncio
import socket
import time

import numpy as np
import pytest

from onboard.control.fbl.quadrotor import AttitudeConfig, thrust_attitude
from onboard.vehicle.link import LinkConfig, LinkError, SetpointENU, AutopilotLink
from sitl.ports import free_port
from sitl.vehicle.px4 import EmulatedPX4, VehicleConfig

pytestmark = pytest.mark.realtime  # flights against the clock: see tests/conftest.py


def _vehicle(instance: int = 1, **kw) -> tuple[EmulatedPX4, LinkConfig]:
    companion = free_port()
    v = EmulatedPX4(VehicleConfig(instance=instance, companion_port=companion, port=free_port(), **kw)).start()
    return v, LinkConfig(url=f"udpin://127.0.0.1:{companion}", connect_timeout_s=10)


async def _hover_in_offboard(link: AutopilotLink, v: EmulatedPX4) -> None:
    """Arm, take off to 1.5 m and enter offboard holding the position reached."""
    await link.arm()
    await link.takeoff(1.5)
    await link.start_offboard(SetpointENU(position_m=v.quad.p.copy()))


async def _until(cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        await asyncio.sleep(0.05)


def test_fly_through_mavsdk():
    v, cfg = _vehicle()

    async def fly():
        async with AutopilotLink(cfg) as link:
            assert [e for _, e in link.events][:2] == ["connected to system 1", "gate 'healthy (local position, home, armable)' passed"]
            hover = await link.read_param("MPC_THR_HOVER")  # the airframe's own (attitude setpoints scale by it)
            assert abs(hover - v.quad.P.mass_kg * 9.81 / v.quad.max_thrust_n) < 1e-3
            await link.arm()
            await link.takeoff(2.0)
            await _until(lambda: abs(v.quad.p[2] - 2.0) < 0.15 and v.mode_name == "AUTO.LOITER", 8, "hover at 2 m")
            await link.start_offboard(SetpointENU(position_m=v.quad.p.copy()))
            assert v.mode_name == "OFFBOARD"
            for _ in range(80):  # position
                await link.setpoint(SetpointENU(position_m=np.array([1.0, 0.5, 2.0])))
                await asyncio.sleep(0.05)
            assert np.linalg.norm(v.quad.p - [1.0, 0.5, 2.0]) < 0.1
            assert np.linalg.norm(link.latest.position_m - v.quad.p) < 0.05  # ENU telemetry through NED
            for _ in range(40):  # velocity
                await link.setpoint(SetpointENU(velocity_mps=np.array([0.0, -0.5, 0.0])))
                await asyncio.sleep(0.05)
            assert np.linalg.norm(v.quad.v - [0.0, -0.5, 0.0]) < 0.1
            accels = []
            for _ in range(20):  # acceleration (feed-forward only, as PX4's acceleration setpoint)
                await link.setpoint(SetpointENU(acceleration_mps2=np.array([0.6, 0.0, 0.0])))
                await asyncio.sleep(0.05)
                accels.append(v.quad.accel.copy())
            assert abs(np.mean(accels[5:], axis=0)[0] - 0.6) < 0.25
            def tilt_deg() -> float:
                return float(np.degrees(np.arccos(v.quad.R[2, 2])))

            # attitude (SET_ATTITUDE_TARGET) through the law: heading east, rolled 10° right
            # (thrust leaning south), level flight; the hover thrust is the vehicle's MPC_THR_HOVER
            law = AttitudeConfig().law(hover)
            att = thrust_attitude(np.array([0.0, -9.81 * np.tan(np.radians(10.0)), 0.0]), np.zeros(3), 0.0, law)
            sp = SetpointENU(attitude_enu_flu=att.R_enu_flu, thrust=att.thrust)
            end = time.monotonic() + 3.0
            for k in range(10):
                await link.setpoint(sp)  # a period's setpoint, and one between periods (not feeding the watchdog)
                await asyncio.sleep(0.025)
                assert await link.refresh(sp)
                await asyncio.sleep(0.025)
            while abs(tilt_deg() - 10.0) >= 3.0 and time.monotonic() < end:  # a loaded machine delays the stream
                await link.setpoint(sp)
                await asyncio.sleep(0.05)
            assert abs(tilt_deg() - 10.0) < 3.0 and v.quad.R[1, 2] < 0  # facing east, rolled right: thrust leans south
            assert abs(v.quad.v[2]) < 0.3  # the thrust holds the altitude
            with pytest.raises(LinkError, match="thrust in \\[0, 1\\]"):
                await link.setpoint(SetpointENU(attitude_enu_flu=att.R_enu_flu, thrust=1.5))
            with pytest.raises(LinkError, match="unsupported setpoint combination"):
                await link.setpoint(SetpointENU(attitude_enu_flu=att.R_enu_flu, thrust=0.5,
                                                acceleration_mps2=np.zeros(3)))
            await link.stop_offboard()
            await link.land()
            await _until(lambda: not v.armed, 15, "land and disarm")
            await _until(lambda: not link.latest.armed and link.latest.landed_state == "ON_GROUND", 3, "telemetry")

    try:
        asyncio.run(fly())
    finally:
        v.stop()
    assert [e for _, e in v.events if e.startswith(("mode", "armed", "disarmed"))][-2:] == [
        "mode AUTO.LAND: commanded", "disarmed: landed"]


def test_offboard_is_refused_without_a_setpoint_stream():
    v, cfg = _vehicle()

    async def go():
        from mavsdk.plugins.offboard import OffboardError
        async with AutopilotLink(cfg) as link:
            await link.arm()
            await link.takeoff(1.5)
            await link.offboard.set_position_ned(link._to_mavsdk(SetpointENU(position_m=v.quad.p.copy()))["p"])
            with pytest.raises(OffboardError, match="COMMAND_DENIED"):
                await link.offboard.start()  # one setpoint, not a second of them
            assert v.mode_name != "OFFBOARD"
            await link.start_offboard(SetpointENU(position_m=v.quad.p.copy()))  # streams first
            assert v.mode_name == "OFFBOARD"
            await link.stop_offboard()

    try:
        asyncio.run(go())
    finally:
        v.stop()
    assert any("Offboard denied" in e for _, e in v.events)


def test_offboard_loss_triggers_the_configured_action_and_params_are_checked():
    v, cfg = _vehicle(params={"COM_OBL_RC_ACT": 4, "COM_OF_LOSS_T": 0.5})

    async def go():
        wrong = cfg.model_copy(update={"expected_params": {"COM_OBL_RC_ACT": 3}})
        async with AutopilotLink(wrong) as link:
            with pytest.raises(LinkError, match="COM_OBL_RC_ACT = 4, expected 3"):
                await link.arm()
            assert not v.armed  # refused before arming
        right = cfg.model_copy(update={"expected_params": {"COM_OBL_RC_ACT": 4, "COM_OF_LOSS_T": 0.5}})
        async with AutopilotLink(right) as link:
            await _hover_in_offboard(link, v)
            link.watchdog.stop()  # as if the process died: no watchdog, no land on close
        # the link is gone (and MAVSDK's re-sending with it): the vehicle must act on its own
        await _until(lambda: v.mode_name == "AUTO.LAND", 3, "COM_OBL_RC_ACT = 4 (land)")
        await _until(lambda: not v.armed, 15, "landed and disarmed")

    try:
        asyncio.run(go())
    finally:
        v.stop()
    assert any("Failsafe: offboard setpoints lost: land" in e for _, e in v.events)


def test_watchdog_brakes_then_holds_then_lands():
    v, cfg = _vehicle()
    cfg = cfg.model_copy(update={"hold_after_misses": 8, "land_after_misses": 30})

    async def go():
        async with AutopilotLink(cfg) as link:
            await _hover_in_offboard(link, v)
            for _ in range(20):  # fly east at 0.6 m/s, then the owner dies
                await link.setpoint(SetpointENU(velocity_mps=np.array([0.6, 0.0, 0.0])))
                await asyncio.sleep(0.05)
            await _until(lambda: link.watchdog_stage == "brake", 1, "brake")
            speed_at_brake = abs(v.quad.v[0])
            # a setpoint between periods (the attitude law's) never overrides the brake
            assert not await link.refresh(SetpointENU(velocity_mps=np.array([0.6, 0.0, 0.0])))
            await _until(lambda: link.watchdog_stage == "hold" and v.mode_name == "AUTO.LOITER", 2, "hold")
            assert speed_at_brake > 0.45 and abs(v.quad.v[0]) < 0.75 * speed_at_brake  # braking
            await _until(lambda: v.mode_name == "AUTO.LAND", 3, "land")
            await _until(lambda: not v.armed, 15, "landed and disarmed")
            with pytest.raises(LinkError, match="watchdog commanded land"):
                await link.setpoint(SetpointENU(velocity_mps=np.zeros(3)))
            return [e for _, e in link.events if e.startswith("watchdog")]

    try:
        stages = asyncio.run(go())
    finally:
        v.stop()
    assert [s.split(": ")[-1] for s in stages] == ["braking", "hold", "land"]


def test_watchdog_brakes_a_blocked_event_loop():
    # An acceleration setpoint, then the event loop blocks for 3 s (a C call, a blocking
    # write): MAVSDK keeps re-sending the acceleration; the watchdog's own thread must brake.
    v, cfg = _vehicle()

    async def go():
        async with AutopilotLink(cfg) as link:
            await _hover_in_offboard(link, v)
            for _ in range(10):
                await link.setpoint(SetpointENU(acceleration_mps2=np.array([0.8, 0.0, 0.0])))
                await asyncio.sleep(0.05)
            stalled_at, p_stall = time.monotonic(), v.quad.p.copy()
            path = []
            end = stalled_at + 3.0
            while time.monotonic() < end:  # blocking: no await in here
                path.append(v.quad.p.copy())
                time.sleep(0.02)
            return link.watchdog.acted_at, stalled_at, p_stall, np.array(path), v.mode_name

    try:
        acted, stalled_at, p_stall, path, mode = asyncio.run(go())
    finally:
        v.stop()
    assert acted["brake"] - stalled_at < 0.3  # braking within 0.3 s of the stall
    travel = float(np.linalg.norm(path[:, :2] - p_stall[:2], axis=1).max())
    assert travel < 0.3, f"{travel:.2f} m travelled past the stall point"
    assert "hold" in acted and "land" in acted and mode == "AUTO.LAND"  # the stall outlived both


def test_closing_the_link_in_offboard_lands():
    v, cfg = _vehicle()

    async def go():
        async with AutopilotLink(cfg) as link:
            await _hover_in_offboard(link, v)
            raise RuntimeError("the owner fails")

    try:
        with pytest.raises(RuntimeError, match="the owner fails"):
            asyncio.run(go())
        assert v.mode_name == "AUTO.LAND"
    finally:
        v.stop()


def test_four_vehicles_with_four_links():
    pairs = [_vehicle(instance=i) for i in range(1, 5)]

    async def fly(cfg):
        async with AutopilotLink(cfg) as link:
            await link.arm()
            await link.takeoff(1.0 + 0.5 * (link.system is not None))
            return link.latest.position_m[2]

    async def all_of_them():
        return await asyncio.gather(*(fly(cfg) for _, cfg in pairs))

    try:
        heights = asyncio.run(all_of_them())
    finally:
        for v, _ in pairs:
            v.stop()
    assert all(h > 1.3 for h in heights)
    assert sorted(v.sysid for v, _ in pairs) == [1, 2, 3, 4]


def test_malformed_and_unexpected_mavlink_crash_neither_side():
    from pymavlink.dialects.v20 import common as mav

    v, cfg = _vehicle()
    rng = np.random.default_rng(0)

    async def go():
        async with AutopilotLink(cfg) as link:
            port = int(cfg.url.rsplit(":", 1)[1])
            junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            encoder = mav.MAVLink(None, srcSystem=200, srcComponent=1)
            for i in range(300):
                blob = bytes(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
                if i % 3 == 0:
                    blob = b"\xfd" + blob  # looks like a MAVLink 2 frame start
                junk.sendto(blob, ("127.0.0.1", v.cfg.port))  # at the vehicle
                junk.sendto(blob, ("127.0.0.1", port))  # at MAVSDK
            # let the vehicle drain the flood first: a full UDP receive buffer would drop the
            # odd messages below, which must each arrive exactly once
            await asyncio.sleep(0.5)
            odd = [encoder.set_position_target_local_ned_encode(0, 1, 1, mav.MAV_FRAME_BODY_FRD, 0, 1, 2, 3, 0, 0, 0, 0, 0, 0, 0, 0),
                   encoder.set_attitude_target_encode(0, 1, 1, 0, [2.0, 0, 0, 0], 0, 0, 0, 0.5),
                   encoder.mission_item_int_encode(1, 1, 0, 0, 16, 0, 0, 0, 0, 0, 0, 0, 0, 0),
                   encoder.command_long_encode(1, 1, 31000, 0, 0, 0, 0, 0, 0, 0, 0)]
            for m in odd:
                junk.sendto(m.pack(encoder), ("127.0.0.1", v.cfg.port))
            junk.close()
            await asyncio.sleep(1.0)
            stamp = link.latest.stamp
            await asyncio.sleep(0.5)
            assert link.latest.stamp > stamp  # telemetry still flowing
            assert 0.0 <= time.monotonic() - link.latest.stamp < 0.1  # when it was measured: just now
            await link.arm()  # and commands still work
            await link.disarm()

    try:
        asyncio.run(go())
    finally:
        v.stop()
    assert v.counters["malformed"] + v.counters["BAD_DATA"] > 0
    assert v.counters["setpoint frame not supported"] == 1
    assert v.counters["attitude setpoint not a unit quaternion"] == 1


def test_vision_only_vehicle_is_healthy_without_gps_and_unhealthy_without_either():
    v, cfg = _vehicle(gps=False, vision=True)

    async def go(config):
        async with AutopilotLink(config) as link:
            return link.latest.health_ok

    try:
        assert asyncio.run(go(cfg))  # VISION_POSITION makes is_local_position_ok true
    finally:
        v.stop()
    v, cfg = _vehicle(gps=False, vision=False)
    try:
        with pytest.raises(LinkError, match="gate 'healthy"):
            asyncio.run(go(cfg.model_copy(update={"health_timeout_s": 2.0})))
    finally:
        v.stop()


def test_local_setpoints_are_relative_to_the_vehicles_home():
    v, cfg = _vehicle(start_enu_m=(-1.5, 2.0, 0.0))
    cfg = cfg.model_copy(update={"home_enu_m": (-1.5, 2.0, 0.0)})

    async def go():
        async with AutopilotLink(cfg) as link:
            assert np.allclose(link.latest.position_m, [-1.5, 2.0, 0.0], atol=0.01)  # mission frame
            await link.arm()
            await link.takeoff(1.0)
            await link.start_offboard(SetpointENU(position_m=np.array([-1.0, 2.0, 1.0])))  # mission frame
            for _ in range(40):
                await link.setpoint(SetpointENU(position_m=np.array([-1.0, 2.0, 1.0])))
                await asyncio.sleep(0.05)
            assert np.linalg.norm(v.quad.p - [-1.0, 2.0, 1.0]) < 0.15
            await link.stop_offboard()

    try:
        asyncio.run(go())
    finally:
        v.stop()


def test_odometry_reaches_the_autopilot_in_its_frame():
    """The onboard estimate forwarded as ODOMETRY: LOCAL_FRD with NED axes from home, velocity in
    the body FRD frame through the autopilot's attitude, position variances from sigma."""
    from pymavlink.dialects.v20 import common as mav

    v, cfg = _vehicle(start_enu_m=(1.0, -2.0, 0.0))
    cfg = cfg.model_copy(update={"home_enu_m": (1.0, -2.0, 0.0)})

    async def go():
        async with AutopilotLink(cfg) as link:
            await _until(lambda: np.all(np.isfinite(link.latest.attitude_wxyz_ned)), 5, "attitude")
            for _ in range(5):
                await link.send_odometry(time.time(), np.array([1.5, -1.0, 2.0]), np.array([0.3, 0.0, 0.0]),
                                         sigma_m=np.array([0.01, 0.02, 0.03]))
                await asyncio.sleep(0.05)
            await _until(lambda: len(v.odometry_receipts) >= 5, 3, "ODOMETRY at the vehicle")

    try:
        asyncio.run(go())
        _, frame, kind, ned, vel, cov = v.odometry_receipts[-1]
        assert frame == mav.MAV_FRAME_LOCAL_FRD and kind == mav.MAV_ESTIMATOR_TYPE_VISION
        np.testing.assert_allclose(ned, [1.0, 0.5, -2.0], atol=1e-5)  # (E 0.5, N 1.0, U 2.0) from home
        # on the ground, facing its start heading: |v_body| = |v|, and east 0.3 m/s has no down part
        assert abs(np.linalg.norm(vel) - 0.3) < 1e-3 and abs(vel[2]) < 0.02
        np.testing.assert_allclose([cov[0], cov[6], cov[11]], [0.02**2, 0.01**2, 0.03**2], rtol=1e-5)
    finally:
        v.stop()


def test_data_link_loss_counts_the_ground_stations_heartbeats_only():
    # PX4's NAV_DLL_ACT watches the ground station (HEARTBEAT type GCS), not the companion
    from pymavlink import mavutil

    v, cfg = _vehicle(params={"NAV_DLL_ACT": 1, "COM_DL_LOSS_T": 1})

    async def go():
        async with AutopilotLink(cfg) as link:
            await _hover_in_offboard(link, v)
            for _ in range(40):  # 2 s of the companion's heartbeats and setpoints: no data link loss
                await link.setpoint(SetpointENU(position_m=v.quad.p.copy()))
                await asyncio.sleep(0.05)
            assert v.mode_name == "OFFBOARD"
            gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.cfg.port}", source_system=255, dialect="common")
            for _ in range(5):
                gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                await link.setpoint(SetpointENU(position_m=v.quad.p.copy()))
                await asyncio.sleep(0.1)
            gcs.close()  # the ground station goes silent
            for _ in range(40):
                await link.setpoint(SetpointENU(position_m=v.quad.p.copy()))
                await asyncio.sleep(0.05)
                if v.mode_name != "OFFBOARD":
                    break
            assert v.mode_name == "AUTO.LOITER", v.mode_name

    try:
        asyncio.run(go())
    finally:
        v.stop()
    assert any("data link lost" in e for _, e in v.events)


def test_a_ground_station_on_its_own_link_watches_the_flight_and_gets_its_own_answers():
    """QGroundControl's view (`gcs_port`, 14550 in a flight): every stream comes to it too,
    what it asks is answered to it alone, and MAVSDK flies as before."""
    from pymavlink import mavutil

    qgc_port = free_port()
    qgc = mavutil.mavlink_connection(f"udpin:127.0.0.1:{qgc_port}", source_system=255, dialect="common")
    v, cfg = _vehicle(gcs_port=qgc_port)

    async def go():
        async with AutopilotLink(cfg) as link:
            seen = {}
            deadline = time.monotonic() + 5
            while len(seen) < 3 and time.monotonic() < deadline:
                m = qgc.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"], blocking=True,
                                   timeout=0.5)
                if m is not None and m.get_srcSystem() == 1:
                    seen[m.get_type()] = m
                await asyncio.sleep(0)
            assert set(seen) == {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"}, seen
            qgc.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            qgc.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
            answer = qgc.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
            assert answer is not None and answer.param_id == "COM_OBL_RC_ACT"
            await link.arm()  # MAVSDK's link flies on
            await link.takeoff(1.0)
            armed = qgc.recv_match(type="HEARTBEAT", blocking=True, timeout=2,
                                   condition="HEARTBEAT.base_mode & 128")  # the ground station sees it armed
            assert armed is not None
            await link.land()

    try:
        asyncio.run(go())
    finally:
        v.stop()
        qgc.close()
    assert v.counters["PARAM_REQUEST_READ"] >= 1 and v.last_gcs_hb is not None  # the GCS counts as the data link


def test_answers_go_back_on_the_link_that_asked():
    from pymavlink import mavutil

    qgc_port, companion_port = free_port(), free_port()
    qgc = mavutil.mavlink_connection(f"udpin:127.0.0.1:{qgc_port}", source_system=255, dialect="common")
    companion = mavutil.mavlink_connection(f"udpin:127.0.0.1:{companion_port}", source_system=254, dialect="common")
    v = EmulatedPX4(VehicleConfig(companion_port=companion_port, port=free_port(), gcs_port=qgc_port)).start()
    try:
        for link in (qgc, companion):  # each hears the vehicle, so it knows where to write
            assert link.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
        qgc.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
        assert qgc.recv_match(type="PARAM_VALUE", blocking=True, timeout=3) is not None
        assert companion.recv_match(type="PARAM_VALUE", blocking=True, timeout=1) is None  # not asked: not told
        companion.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        assert companion.recv_match(type="PARAM_VALUE", blocking=True, timeout=3).param_id == "COM_OF_LOSS_T"
        assert qgc.recv_match(type="PARAM_VALUE", blocking=True, timeout=1) is None
    finally:
        v.stop()
        qgc.close()
        companion.close()


def test_an_unknown_airframe_is_named():
    with pytest.raises(ValueError, match="airframe must be one of default, sih, got 'x500'"):
        VehicleConfig(airframe="x500")


def test_offboard_refused_on_a_short_stream_is_streamed_again_and_entered():
    """PX4 enters OFFBOARD only on a steady stream (the emulator: above 2 Hz for a second); a
    stream cut short, as a loaded computer's can be, is refused once and then streamed again."""
    v, cfg = _vehicle()

    async def fly():
        async with AutopilotLink(cfg) as link:
            await link.arm()
            await link.takeoff(1.5)
            await link.start_offboard(SetpointENU(position_m=v.quad.p.copy()), stream_s=0.3)
            assert v.mode_name == "OFFBOARD"
            assert any("offboard start refused" in e and "streaming the setpoint 1.2 s more" in e
                       for _, e in link.events), link.events

    try:
        asyncio.run(fly())
    finally:
        v.stop()


def test_offboard_reentered_after_hold_though_a_heartbeat_comes_before_the_start():
    """Outside OFFBOARD, MAVSDK forgets its setpoint at each autopilot heartbeat (3 s after its
    last start); a heartbeat between the last setpoint and Offboard.start makes the start fail
    NO_SETPOINT_SET. Re-entering after Hold sets the setpoint again and enters (here the
    heartbeat is waited for, so the stream also broke: PX4 refuses once more and it is
    streamed again)."""
    v, cfg = _vehicle()

    async def fly():
        async with AutopilotLink(cfg) as link:
            await _hover_in_offboard(link, v)
            await link.hold()
            await _until(lambda: v.mode_name == "AUTO.LOITER", 3, "hold")
            await asyncio.sleep(3.5)  # past MAVSDK's grace after its last start
            real_start, calls = link.offboard.start, []

            async def start_after_a_heartbeat():
                calls.append(time.monotonic())
                if len(calls) == 1:
                    await asyncio.sleep(1.5)  # the emulator's heartbeat is 1 Hz
                return await real_start()

            link.offboard.start = start_after_a_heartbeat
            await link.start_offboard(SetpointENU(position_m=v.quad.p.copy()), stream_s=0.2)
            assert v.mode_name == "OFFBOARD"
            refusals = [e for _, e in link.events if "offboard start refused" in e]
            # the setpoint set again; the stream it broke is then refused, streamed and entered
            assert "NO_SETPOINT_SET" in refusals[0] and "setting the setpoint again" in refusals[0], refusals

    try:
        asyncio.run(fly())
    finally:
        v.stop()


def test_side_by_side_flights_never_claim_the_same_ports():
    from sitl.ports import claim_udp_block

    # 12 ports: wherever the first block of 4 lies, another 4 fit beside it, but never 9
    a, locks_a = claim_udp_block(4, 30000, 30012)
    try:
        b, locks_b = claim_udp_block(4, 30000, 30012)
        assert not set(range(a, a + 4)) & set(range(b, b + 4))
        assert 30000 <= min(a, b) and max(a, b) + 4 <= 30012
        for f in locks_b:
            f.close()
        with pytest.raises(RuntimeError, match="no block of 9 free UDP ports in 30000..30012"):
            claim_udp_block(9, 30000, 30012)
    finally:
        for f in locks_a:
            f.close()


@pytest.mark.parametrize("climb_mps, passes", [(0.2, True), (0.0, False)])
def test_the_takeoff_gate_waits_while_the_vehicle_climbs_and_names_a_stalled_climb(climb_mps, passes):
    """A slow climb (a simulator starved of CPU) passes after the no-progress timeout; a stall fails."""
    link = AutopilotLink(LinkConfig(command_timeout_s=0.6, home_enu_m=(0.0, 0.0, 0.0)))
    link.latest.position_m = np.zeros(3)
    link.latest.flight_mode, link.latest.armed = "TAKEOFF", True

    async def climb():
        while True:
            await asyncio.sleep(0.05)
            link.latest.position_m = link.latest.position_m + [0.0, 0.0, climb_mps * 0.05]

    async def go():
        climber = asyncio.create_task(climb())
        try:
            start = time.monotonic()
            await link._climb_gate(0.5)  # 0.3 m to climb: 1.5 s at 0.2 m/s, > the 0.6 s timeout
            return time.monotonic() - start
        finally:
            climber.cancel()

    if passes:
        assert asyncio.run(go()) > 1.0
        assert link.events[-1][1] == "gate 'at takeoff altitude 0.5 m' passed"
    else:
        with pytest.raises(LinkError, match=r"no climb for 0.6 s at 0.00 m above home \(mode TAKEOFF, armed\)"):
            asyncio.run(go())
