"""How a flight's control periods are counted from the onboard log."""

from sitl.harness import missed_periods


def test_periods_a_late_loop_skipped_count_as_missed():
    # 20 Hz: rows at 0.00, 0.05, 0.10; then the loop woke 0.2 s late and skipped three
    # periods (no rows for 0.15, 0.20, 0.25); 0.30 ran, 0.35 started 0.06 s late
    t = [0.0, 0.05, 0.10, 0.30, 0.35, 0.40]
    late = [0.001, 0.002, 0.001, 0.004, 0.06, 0.002]
    rows = [{"t_plan": a, "late_s": b} for a, b in zip(t, late)]
    assert missed_periods(rows, 0.05) == (4, 3)
    assert missed_periods(rows[:3], 0.05) == (0, 0)
    assert missed_periods([], 0.05) == (0, 0)
