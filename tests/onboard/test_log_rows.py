"""Reading the onboard service's flight log: phases, a log still being written, a damaged one."""

import json

import pytest

from onboard.log_rows import PHASES, read_log


def test_rows_by_phase_and_a_half_written_last_line(tmp_path):
    rows = [{"t": 1.0, "phase": "takeoff"}, {"t": 2.0, "phase": "hover"}, {"t": 3.0, "phase": "plan", "u": [0, 0, 0]},
            {"t": 4.0, "u": [0, 0, 1]}, {"t": 5.0, "phase": "landing"}]  # the 4th: written before phases existed
    log = tmp_path / "onboard.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"t": 6.0, "pha')
    assert [r["t"] for r in read_log(log)] == [3.0, 4.0]  # the plan's periods
    assert [r["t"] for r in read_log(log, PHASES)] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert [r["t"] for r in read_log(log, ("hover", "landing"))] == [2.0, 5.0]


def test_a_damaged_line_inside_the_log_is_named(tmp_path):
    log = tmp_path / "onboard.jsonl"
    log.write_text('{"t": 1.0}\nnot json\n{"t": 2.0}\n')
    with pytest.raises(ValueError, match=r"onboard.jsonl, line 2: not a JSON row"):
        read_log(log)
