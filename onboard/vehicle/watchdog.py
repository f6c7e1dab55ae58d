"""The setpoint watchdog: brake, hold, land when the control loop stops sending setpoints.

MAVSDK re-sends the last offboard setpoint at 20 Hz by itself, so a control loop that dies
or hangs would never trip PX4's offboard-loss failsafe: the drone would fly on along its
last acceleration. This watchdog runs in its own thread, with its own clock
(``time.monotonic``), and talks to the autopilot through MAVSDK's blocking plugin calls
(ctypes calls into the C++ core, which release the GIL). An asyncio loop that is blocked —
a C call, a blocking write, ``time.sleep`` in a coroutine — cannot stop it; neither can an
exception that leaves the loop. What it cannot survive is the process itself dying, or a
C extension holding the GIL for the whole stall; then PX4's own offboard-loss failsafe
(``COM_OF_LOSS_T``, checked by the link before arming) is what is left.

Stages, from the last setpoint the owner fed (``feed``):

* late by more than ``deadline_s``: **brake** — an acceleration of ``brake_mps2`` against
  the horizontal velocity of the last setpoint's time, for as long as that takes to stop,
  then a zero-velocity offboard setpoint (MAVSDK then re-sends that one). A velocity
  setpoint alone would brake at the autopilot's velocity gain (about 1.8 /s: 0.4 m from
  0.75 m/s); the deceleration stops in v²/(2·brake_mps2) (0.09 m at 3 m/s²);
* ``hold_after_misses`` periods missed: **hold** (PX4 Hold/Loiter; offboard is left);
* ``land_after_misses`` periods missed: **land**.

A setpoint fed while braking returns control to the owner; after hold the owner must enter
offboard again. Every stage is an event (``on_event``).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

import numpy as np

class SetpointWatchdog:
    """Watches the owner's setpoints from its own thread (see the module docstring).

    Args:
        offboard: MAVSDK's blocking Offboard plugin of the vehicle (``OffboardAsync._plugin``:
            the same plugin the owner streams through, so that its re-sent setpoint is replaced).
        action: MAVSDK's blocking Action plugin of the vehicle.
        period_s: the owner's setpoint period (s); misses are counted in these.
        deadline_s: a setpoint older than this (s) is a missed deadline.
        hold_after_misses, land_after_misses: periods missed before hold, before land.
        on_event: called with a sentence for every stage (from the watchdog's thread).
        brake_mps2: the braking deceleration (m/s²; 0: a zero-velocity setpoint at once).
        poll_s: how often the thread looks (s).
    """

    def __init__(self, offboard, action, period_s: float, deadline_s: float, hold_after_misses: int,
                 land_after_misses: int, on_event: Callable[[str], None], brake_mps2: float = 3.0,
                 poll_s: float = 0.01) -> None:
        self._offboard, self._action = offboard, action
        self.period_s, self.deadline_s = period_s, deadline_s
        self.hold_after, self.land_after = hold_after_misses, land_after_misses
        self._on_event, self.poll_s, self.brake_mps2 = on_event, poll_s, brake_mps2
        self._velocity_ned = np.zeros(3)  # m/s, at the last feed
        self._decelerate_until: float | None = None  # time.monotonic() of the switch to zero velocity
        self._lock = threading.Lock()
        self._last_feed = time.monotonic()
        self._stage = ""
        self.misses = 0
        self.acted_at: dict[str, float] = {}  # stage → time.monotonic() when it was commanded
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def stage(self) -> str:
        """"" (the owner flies), "brake", "hold" or "land"."""
        return self._stage

    @property
    def watching(self) -> bool:
        """The thread runs (between ``start`` and ``stop``)."""
        return self._thread is not None

    def start(self) -> None:
        """Start watching from now (the owner's first setpoint counts as just fed)."""
        with self._lock:
            self._last_feed, self._stage, self.misses = time.monotonic(), "", 0
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="setpoint-watchdog", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop watching (offboard left on purpose); returns when the thread has ended."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None

    def feed(self, velocity_ned_mps: np.ndarray | None = None) -> bool:
        """The owner sent a setpoint now, the vehicle moving at ``velocity_ned_mps`` (NED, m/s;
        what braking will stop); returns True when that ends a braking stage."""
        with self._lock:
            self._last_feed = time.monotonic()
            if velocity_ned_mps is not None and np.all(np.isfinite(velocity_ned_mps)):
                self._velocity_ned = np.asarray(velocity_ned_mps, float)
            resumed = self._stage == "brake"
            if self._stage in ("", "brake"):
                self._stage, self.misses, self._decelerate_until = "", 0, None
        if resumed:
            self._on_event("owner back: setpoints resumed")
        return resumed

    def _zero_velocity(self) -> None:
        from mavsdk.plugins.offboard import VelocityNedYaw

        self._offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, math.nan))

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            with self._lock:
                stop_now = self._decelerate_until is not None and time.monotonic() >= self._decelerate_until
                if stop_now:
                    self._decelerate_until = None
            if stop_now:  # decelerated: hold zero velocity
                try:
                    self._zero_velocity()
                except Exception as exc:  # noqa: BLE001
                    self._on_event(f"watchdog: zero velocity failed: {exc}")
            with self._lock:
                late = time.monotonic() - self._last_feed
                if late <= self.deadline_s or self._stage == "land":
                    continue
                self.misses = int((late - self.deadline_s) / self.period_s) + 1
                stage = {"": "brake", "brake": "hold" if self.misses >= self.hold_after else "",
                         "hold": "land" if self.misses >= self.land_after else ""}[self._stage]
                if not stage:
                    continue
                self._stage = stage
                self.acted_at[stage] = time.monotonic()
            self._act(stage, late)

    def _act(self, stage: str, late_s: float) -> None:
        from mavsdk.plugins.offboard import AccelerationNed

        what = {"brake": f"deadline missed by {late_s * 1e3:.0f} ms: braking",
                "hold": f"{self.misses} periods missed: hold", "land": f"{self.misses} periods missed: land"}[stage]
        self._on_event(f"watchdog: {what}")
        try:
            if stage == "brake":
                v = self._velocity_ned[:2]
                speed = float(np.hypot(*v))
                if self.brake_mps2 > 0 and speed > 0.05:
                    a = -v / speed * self.brake_mps2
                    self._offboard.set_acceleration_ned(AccelerationNed(float(a[0]), float(a[1]), 0.0))
                    with self._lock:
                        self._decelerate_until = time.monotonic() + speed / self.brake_mps2
                else:
                    self._zero_velocity()
            elif stage == "hold":
                self._action.hold()
            else:
                self._action.land()
        except Exception as exc:  # noqa: BLE001 — keep watching; the next stage may work
            self._on_event(f"watchdog: {stage} failed: {exc}")
