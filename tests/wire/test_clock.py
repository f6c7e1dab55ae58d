"""The clock offset to the ground station over real Zenoh sessions on loopback, and the
onboard service's refusal to fly with a clock that is off."""

import asyncio

import pytest

from tests.wire.test_plans_zenoh import fleet  # noqa: F401 — the fixture
from wire.clock import ClockOffset, ClockServer, ClockUnmeasured, measure_clock_offset
from wire.session import SessionConfig, open_session


def test_offset_on_one_machine_is_within_its_round_trip(fleet):  # noqa: F811
    from wire.signing import load_private_key

    drone = open_session(SessionConfig(mode="client", connect=[fleet["endpoint"]]))
    server = ClockServer(fleet["gs"], "alpha", fleet["intruder"])  # a key the drone does not trust...
    try:
        with pytest.raises(ClockUnmeasured, match="2 answers that did not verify"):  # ...is ignored
            measure_clock_offset(drone, "alpha", fleet["key"], samples=2, timeout_s=0.5)
        server.close()
        server = ClockServer(fleet["gs"], "alpha", load_private_key(fleet["public"].with_suffix(".key")))
        measured = measure_clock_offset(drone, "alpha", fleet["key"], samples=5)
        assert measured is not None and measured.samples == 5
        assert abs(measured.offset_s) <= measured.rtt_s / 2 + 1e-3  # the same clock
    finally:
        server.close()
        drone.close()


class _Link:
    def __init__(self, measured):
        self.measured = measured

    def clock_offset(self):
        if self.measured is None:
            raise ClockUnmeasured("no signed answer to 5 queries")
        return self.measured


@pytest.mark.parametrize("measured, flies, words", [
    (ClockOffset(0.004, 0.002, 5), True, "clock offset to the ground station +4.0 ms"),
    (ClockOffset(-0.35, 0.002, 5), False, "beyond failsafe.max_clock_offset_s (0.1 s): not flying"),
    (None, False, "not measured (no signed answer to 5 queries): not flying"),
])
def test_the_service_refuses_to_fly_on_a_clock_that_is_off(tmp_path, measured, flies, words):
    from onboard.service import OnboardConfig, OnboardService

    svc = OnboardService(OnboardConfig(vehicle="d1", public_key=tmp_path / "gs.pub", state_dir=tmp_path))
    assert asyncio.run(svc._clock_ok(_Link(measured))) is flies
    assert words in svc.events[-1]
