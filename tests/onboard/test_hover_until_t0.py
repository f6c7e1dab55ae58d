"""The onboard service's hover before t0: a silent estimator is started again off the loop,
and the hover setpoints stream on meanwhile (a blocked loop is a stalled one to the
watchdog). The autopilot link and the estimator process are stand-ins here: what is tested
is the service's own loop."""

import asyncio
import time
from types import SimpleNamespace

import numpy as np

from onboard.estimator_process import EstimatorError
from onboard.service import OnboardConfig, OnboardService


class _Link:
    def __init__(self) -> None:
        self.setpoint_times: list[float] = []
        self.latest = SimpleNamespace(position_m=np.array([0.0, 0.0, 1.0]), velocity_mps=np.zeros(3),
                                      attitude_wxyz_ned=(1.0, 0.0, 0.0, 0.0), stamp=time.monotonic())

    async def setpoint(self, _sp) -> None:
        self.setpoint_times.append(time.monotonic())


class _SilentEstimator:
    """Never ready; says so once its first wait is over; takes 1 s to stop."""

    ready = False

    def __init__(self) -> None:
        self.started, self.stopped = time.monotonic(), False

    def check_ready(self, timeout_s) -> bool:
        if time.monotonic() - self.started > timeout_s:
            raise EstimatorError(f"no camera frame reached the estimator within {timeout_s:g} s")
        return False

    def stop(self) -> None:
        time.sleep(1.0)  # a child that is slow to end: stop() joins it
        self.stopped = True


class _ReadyEstimator:
    ready = True

    def __init__(self) -> None:
        self.reanchored = 0

    def reanchor(self, *_args) -> None:
        self.reanchored += 1


def test_a_silent_estimator_is_started_again_while_the_hover_setpoints_stream(tmp_path, monkeypatch):
    monkeypatch.setattr("onboard.service.ESTIMATOR_FIRST_WAIT_S", 0.3)
    monkeypatch.setattr("onboard.service.ESTIMATOR_RESTART_LEAD_S", 0.5)
    service = OnboardService(OnboardConfig(vehicle="d1", public_key=tmp_path / "gs.pub"))
    fresh = _ReadyEstimator()

    def start_estimator(_ctl, _ap):
        time.sleep(0.5)  # spawning an interpreter on a busy computer
        return fresh

    monkeypatch.setattr(service, "_start_estimator", start_estimator)
    link, silent = _Link(), _SilentEstimator()
    plan = SimpleNamespace(t0=time.time() + 2.5, p_m=np.array([[0.0, 0.0, 1.0]]))
    flying = asyncio.run(service._hover_until_t0(link, None, plan, silent))
    assert flying is fresh and service._worker is fresh and silent.stopped
    assert fresh.reanchored == 1  # restarted from the autopilot's pose before t0
    assert any("the estimator starts again" in e for e in service.events)
    gaps = np.diff(link.setpoint_times)
    assert len(gaps) > 30 and gaps.max() < 0.5, gaps.max()  # stop (1 s) and start (0.5 s) never held the loop
