"""The flight figure ``flight.png`` of a SITL flight (matplotlib, headless).

Eight panels, every time in seconds since the plan's t0 and every position ENU metres in the
mission frame: from above (the sets coloured by role, each drone's planned and flown path and
its tube, :mod:`groundstation.plot`); altitude (planned and flown, takeoff to landing);
tracking error |true − planned|∞ against the tube; estimate error |estimate − true|∞ of the
position the controller used, per control period; the exact robustness over time of each
top-level conjunct's argument on the flown (true) trajectory; the estimator setting chosen
(the contract); the estimator's energy (its CPU time × :data:`CORE_WATTS`); how late each
control period started.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.mission import Mission  # noqa: E402
from groundstation.plot import draw_conjuncts_over_time, draw_sets_from_above, draw_tube_from_above  # noqa: E402
from groundstation.stl import Spec  # noqa: E402
from onboard.control.config import ControllerConfig  # noqa: E402

CORE_WATTS = ControllerConfig().core_power_w
"""Power of one busy companion-computer core, W: the report's estimator energy is its CPU
time times this (an assumption about the hardware, not a measurement)."""


def _settings_in_order(logs: dict[str, list[dict]]) -> list[str]:
    return sorted({row["setting"] for rows in logs.values() for row in rows},
                  key=lambda k: (len(k), k))  # "50" < "100" < "200" < "400"


def plot_flight(path: str | Path, mission: Mission, doc: dict, signals: dict[str, np.ndarray], t: np.ndarray,
                tracking: dict[str, tuple[np.ndarray, np.ndarray]], true_states: dict[str, np.ndarray],
                logs: dict[str, list[dict]], period_s: float) -> None:
    """Write the figure to ``path``.

    Args:
        doc: the plan file's document.
        signals: drone id -> the true position (len(t), 3) at the scoring samples ``t`` (s since t0).
        tracking: drone id -> (|true − planned|∞, tube) at those samples, m (the scoring's).
        true_states: drone id -> the vehicle log's rows (n, ≥ 4): UNIX time s, ENU position m.
        logs: drone id -> the onboard service's per-period rows (jsonl).
        period_s: the control period (s), drawn on the lateness panel.
    """
    fig, axes = plt.subplots(4, 2, figsize=(13, 17))
    (above, alt), (er, est), (rob, co), (en, late) = axes
    settings = _settings_in_order(logs)
    t0 = min((rows[0]["t"] for rows in logs.values() if rows), default=0.0)
    draw_sets_from_above(above, mission)
    for d in doc["drones"]:
        vid = d["id"]
        p = np.array(d["reference"]["p_m"])
        t_ref = np.array(d["reference"]["t_s"])
        line, = above.plot(p[:, 0], p[:, 1], "--", lw=1, label=f"{vid} planned")
        colour = line.get_color()
        f = signals[vid]
        above.plot(f[:, 0], f[:, 1], color=colour, lw=2, label=f"{vid} flown")
        draw_tube_from_above(above, p, np.asarray(d["tube_m"]), colour, every=5)
        truth = np.asarray(true_states[vid], dtype=float)
        alt.plot(t_ref, p[:, 2], "--", color=colour, lw=1, label=f"{vid} planned")
        alt.plot(truth[:, 0] - t0, truth[:, 3], color=colour, lw=1.5, label=f"{vid} flown")
        error, tube = tracking[vid]
        er.plot(t, error, color=colour, label=f"{vid} |flown − planned|∞")
        er.plot(t, tube, color=colour, ls=":", lw=1)
        rows = logs.get(vid, [])
        if not rows:
            continue
        tt = np.array([row["t"] for row in rows]) - t0
        with_estimate = [(row["t"], row["p_est"]) for row in rows if row.get("p_est") is not None]
        if with_estimate:
            te = np.array([a for a, _ in with_estimate])
            pe = np.array([b for _, b in with_estimate], dtype=float)
            true_then = np.column_stack([np.interp(te, truth[:, 0], truth[:, k]) for k in (1, 2, 3)])
            est.plot(te - t0, np.abs(pe - true_then).max(axis=1) * 1e3, color=colour, lw=1, label=vid)
        co.step(tt, [settings.index(row["setting"]) for row in rows], where="post", color=colour, label=vid)
        cpu = [row.get("est_cpu_s") for row in rows]
        if any(c is not None for c in cpu):
            en.plot(tt, [CORE_WATTS * (c or 0.0) for c in cpu], color=colour, label=vid)
        late.plot(tt, [row["late_s"] * 1e3 for row in rows], ".", ms=2, color=colour, label=vid)
    spec = Spec.build(mission.spec.formula, signals={vid: ("x", "y", "z") for vid in signals}, sets=mission.sets,
                      period=float(t[1] - t[0]))
    draw_conjuncts_over_time(rob, spec, signals)
    late.axhline(period_s * 1e3, color="k", lw=0.8, ls="--", label="one period (missed beyond)")
    above.set_title("from above: sets by role, paths and planned tubes")
    alt.set_xlabel("t since t0 (s)")
    alt.set_ylabel("altitude z up (m), takeoff to landing")
    er.set_xlabel("t since t0 (s)")
    er.set_ylabel("tracking error (m); dotted: tube")
    est.set_xlabel("t since t0 (s)")
    est.set_ylabel("estimate error |estimate − true|∞ (mm)")
    rob.set_xlabel("t since t0 (s)")
    rob.set_ylabel("flown robustness at t of each conjunct's argument (m)")
    co.set_yticks(range(len(settings)), settings)
    co.set_xlabel("t since t0 (s)")
    co.set_ylabel("estimator setting chosen (contract)")
    en.set_xlabel("t since t0 (s)")
    en.set_ylabel(f"estimator energy (J, CPU time × {CORE_WATTS:g} W)")
    late.set_xlabel("t since t0 (s)")
    late.set_ylabel("control period started late by (ms)")
    for panel in axes.ravel():
        if panel.get_legend_handles_labels()[0]:  # estimate and energy are empty on the autopilot's position
            panel.legend(fontsize=7)
        panel.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
