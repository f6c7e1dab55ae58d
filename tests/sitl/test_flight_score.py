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


def _contract(setting, error_m, worst_m=None):
    from wire.contracts import SettingContract

    return SettingContract(setting=setting, delay_s=0.005, error_m=error_m, error_m_worst_dataset=worst_m,
                           sigma_m=[0.01, 0.01, 0.01], cpu_s_per_frame=0.002)


def test_a_flights_estimates_are_judged_per_setting_against_the_true_position():
    import numpy as np

    from sitl.estimates_in_flight import MIN_ESTIMATES, estimate_accuracy

    # the truth moves at 1 m/s in x; estimates at 20 Hz between its 200 Hz samples
    t_truth = 100.0 + np.arange(0, 4.0, 0.005)
    truth = np.column_stack([t_truth, t_truth - 100.0, np.zeros_like(t_truth), np.full_like(t_truth, 1.5)])
    rng = np.random.default_rng(0)
    rows = []
    for k in range(60):
        t = 100.0 + 0.05 * k + 0.0125  # between truth samples: interpolated, not the nearest
        setting = "50" if k < 40 else "400"
        error = rng.uniform(-0.02, 0.02, 3) if setting == "50" else np.array([0.0, 0.0, 0.003])
        rows.append({"t": t, "p_est": ([t - 100.0, 0.0, 1.5] + error).tolist(), "est_setting": setting})
    rows.append({"t": 100.3, "p_est": None, "est_setting": "50"})  # refused: counts for none
    rows.append({"t": 100.3, "p_est": [9.0, 9.0, 9.0], "est_setting": None})  # the autopilot's position
    contracts = {"50": _contract("50", 0.015, 0.021), "400": _contract("400", 0.001)}
    accuracy = estimate_accuracy(rows, truth, contracts)
    assert list(accuracy) == ["50", "400"]  # the table's order
    fifty, four_hundred = accuracy["50"], accuracy["400"]
    assert fifty.estimates == 40 and 0.016 < fifty.epsilon_m < 0.02  # p90 of |U(−0.02, 0.02)| ≈ 0.018
    assert fifty.kept  # beyond the pooled ε, within the worst profiled flight's
    assert four_hundred.estimates == 20 == MIN_ESTIMATES and abs(four_hundred.epsilon_m - 0.003) < 1e-6
    assert four_hundred.kept is False  # no worst-flight figure: judged against ε itself
    assert accuracy["50"].to_json()["kept"] is True


def test_too_few_estimates_or_no_contract_are_not_judged():
    import numpy as np

    from sitl.estimates_in_flight import estimate_accuracy

    truth = np.array([[0.0, 0.0, 0.0, 0.0], [10.0, 0.0, 0.0, 0.0]])
    rows = [{"t": 1.0 + k, "p_est": [0.5, 0.0, 0.0], "est_setting": s} for k, s in enumerate(["a"] * 5 + ["b"] * 30)]
    accuracy = estimate_accuracy(rows, truth, {"a": _contract("a", 0.01)})
    assert accuracy["a"].estimates == 5 and accuracy["a"].kept is None  # too few to judge
    assert accuracy["b"].contract_m is None and accuracy["b"].kept is None  # not in the table
    assert list(accuracy) == ["a", "b"]
