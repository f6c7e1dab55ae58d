"""Pictures of a plan (matplotlib, headless): the 3-D scene and the robustness over time.

Left: workspace, sets (no-fly boxes red, other boxes green; balls as wireframes),
trajectories with their waypoints, and each drone's tube drawn as a band of ±tube around
its path in the ground projection. Right: over time (dense samples), the exact robustness of each
top-level conjunct's argument (φ of G[a,b] φ or F[a,b] φ: what the conjunct takes the min
or max of), with the plan's reported robustness as a line.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from groundstation.planner import DENSE_FACTOR, FleetPlan  # noqa: E402
from groundstation.stl.syntax import top_conjuncts  # noqa: E402
from groundstation.qgc import no_fly_sets  # noqa: E402
from groundstation.stl import Always, Eventually, Spec  # noqa: E402
from groundstation.stl.exact import robustness_signal  # noqa: E402
from groundstation.stl.sets import Ball, Box  # noqa: E402


def _box_faces(box: Box) -> list[np.ndarray]:
    (x0, y0, z0), (x1, y1, z1) = box.lo, box.hi
    c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [c[i] for i in idx]


def plot_plan(plan: FleetPlan, path: str | Path) -> None:
    """Write a PNG (or any format matplotlib knows from the suffix) of the plan."""
    m = plan.mission
    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    nofly = no_fly_sets(m)
    for name, s in m.sets.items():
        if isinstance(s, Box):
            colour = "tab:red" if name in nofly else "tab:green"
            ax.add_collection3d(Poly3DCollection(_box_faces(s), alpha=0.15, facecolor=colour,
                                                 edgecolor=colour, linewidths=0.5))
            ax.text(*s.center, name, fontsize=8)
        elif isinstance(s, Ball) and s.dim == 3:
            u, v = np.mgrid[0:2 * np.pi:16j, 0:np.pi:8j]
            ax.plot_wireframe(s.center[0] + s.radius * np.cos(u) * np.sin(v),
                              s.center[1] + s.radius * np.sin(u) * np.sin(v),
                              s.center[2] + s.radius * np.cos(v), color="tab:red", linewidth=0.3)
    t = np.linspace(0, m.horizon, int(round(m.horizon / m.sample_period)) * DENSE_FACTOR + 1)
    for d in plan.drones:
        p = d.trajectory.sample(t)[0]
        line, = ax.plot(p[:, 0], p[:, 1], p[:, 2], label=d.id)
        w = d.trajectory.waypoints
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], s=10, color=line.get_color())
        r = float(d.tube.min())
        for sign in (-1, 1):  # the tube's extent in the ground projection
            ax.plot(p[:, 0] + sign * r, p[:, 1] + sign * r, np.full(len(p), m.workspace.lo[2]),
                    color=line.get_color(), alpha=0.3, linewidth=0.8)
    ax.set_xlim(m.workspace.lo[0], m.workspace.hi[0])
    ax.set_ylim(m.workspace.lo[1], m.workspace.hi[1])
    ax.set_zlim(m.workspace.lo[2], m.workspace.hi[2])
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.legend(fontsize=8)
    tube = min(float(d.tube.min()) for d in plan.drones)
    ax.set_title(f"{m.name}: ρ = {plan.rho:+.3f}, tube ±{tube:.3f} m")

    ax2 = fig.add_subplot(1, 2, 2)
    signals = {d.id: d.trajectory.sample(t)[0] for d in plan.drones}
    h = m.sample_period / DENSE_FACTOR
    for c in top_conjuncts(m.spec.formula)[:12]:
        # G[a,b] φ and F[a,b] φ at t = 0 are decided by φ over time: plot φ's robustness
        inner = c.arg if isinstance(c, (Always, Eventually)) else c
        spec = Spec.build(inner, signals={d.id: ("x", "y", "z") for d in m.drones}, sets=m.sets, period=h)
        rho_t = robustness_signal(spec, signals)
        label = str(c) if len(str(c)) < 50 else str(c)[:47] + "..."
        ax2.plot(np.arange(rho_t.size) * h, rho_t, linewidth=1, label=label)
    ax2.axhline(plan.rho, color="k", linestyle="--", linewidth=1, label=f"plan ρ = {plan.rho:+.3f}")
    ax2.axhline(0, color="grey", linewidth=0.5)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("robustness at t of each conjunct's argument (m)")
    ax2.legend(fontsize=6)
    ax2.set_title("robustness over time (dense samples)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
