"""Pictures of a profile: the error-delay curve and per-frame error traces (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from profiling.profile import SettingRun  # noqa: E402
from wire.contracts import ContractTable  # noqa: E402


def plot_profile(table: ContractTable, runs: list[SettingRun], path: str | Path) -> None:
    """Left: ε against the p90 delay per setting (bars: p50–p99 delay, ±σ error), the control
    period marked; right: |position error| per frame of the first dataset, per setting."""
    fig, (ax, tr) = plt.subplots(1, 2, figsize=(12, 4.5))
    for s in table.settings:
        x = s.delay_s_p90 * 1e3
        xerr = [[x - s.delay_s_p50 * 1e3], [s.delay_s_p99 * 1e3 - x]]
        ax.errorbar(x, s.error_m * 1e3, xerr=xerr, yerr=float(np.mean(s.sigma_m)) * 1e3, fmt="o", capsize=4,
                    label=f"{s.setting}{'' if s.admissible else ' (not admissible)'}")
        ax.annotate(s.setting, (x, s.error_m * 1e3), textcoords="offset points", xytext=(6, 6))
    ax.plot([s.delay_s_p90 * 1e3 for s in table.settings], [s.error_m * 1e3 for s in table.settings], "k:", lw=1)
    ax.axvline(table.control_period_s * 1e3, color="r", ls="--", label=f"control period {table.control_period_s * 1e3:g} ms")
    ax.set_xlabel("delay, p90 (ms)   [bars: p50–p99]")
    ax.set_ylabel("ε: ∞-norm of p90 |position error| (mm)")
    ax.set_title(f"{table.estimator} on {table.dataset}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    for run in runs:
        tr.plot(run.error_t_s[0] - run.error_t_s[0][0], run.error_norm[0] * 1e3, label=run.setting, lw=1)
    tr.set_xlabel("time (s)")
    tr.set_ylabel("|position error| (mm), first dataset")
    tr.grid(True, alpha=0.3)
    tr.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
