"""The live status line of a SITL flight, read from the files its processes write."""

import io
import json

from logicflight import status_line
from logicflight.status_line import status_writer
from sitl.live_status import fleet_status


def test_status_before_t0_shows_each_drones_last_event_then_the_setting_and_margin(tmp_path):
    (tmp_path / "onboard_d1.log").write_text("[12:00|Info ] MAVSDK version\n[d1] connected to system 1\n"
                                             "[d1] autopilot ready\n[d1] plan reach-av")  # the last half written
    line = fleet_status(tmp_path, ["d1", "d2"], t0_unix_s=100.0, duration_s=6.0, now_unix_s=88.0)
    assert line == "t0 in   12 s | d1 autopilot ready | d2 starting"
    rows = [{"p_ap": [0.0, 0.0, 1.0], "p_ref": [0.02, 0.0, 1.0], "tube_m": 0.1, "setting": "200", "fallback": ""},
            {"p_ap": [0.0, 0.05, 1.0], "p_ref": [0.0, 0.0, 1.0], "tube_m": 0.08, "setting": "400",
             "fallback": "soft"}]
    (tmp_path / "onboard_d1.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"t": 1')
    line = fleet_status(tmp_path, ["d1", "d2"], t0_unix_s=100.0, duration_s=6.0, now_unix_s=102.5)
    assert line == "t =  2.5 of 6.0 s (setting, tube margin) | d1 400 soft +0.030 m | d2 -"


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_status_lines_in_place_on_a_terminal_and_plain_and_sparse_elsewhere(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(status_line.time, "monotonic", lambda: clock[0])
    plain = io.StringIO()
    show = status_writer(plain)
    for k in range(12):  # 6 s of calls twice a second: a line every 5 s
        clock[0] = 0.5 * k
        show(f"line {k}")
    show("")
    assert plain.getvalue() == "line 0\nline 10\n"
    clock[0] = 0.0
    term = _Terminal()
    show = status_writer(term)
    for k in range(3):
        clock[0] = 0.5 * k
        show(f"line {k}")
    show("")
    assert term.getvalue() == "\r\x1b[Kline 0\r\x1b[Kline 1\r\x1b[Kline 2\n"
