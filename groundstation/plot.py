"""Pictures of a plan (matplotlib, headless): the 3-D scene, the view from above and the
robustness over time.

Sets are coloured by their role in the spec (:mod:`groundstation.set_roles`: no-fly red,
goal green, patrol blue, keep-in grey, other purple). Left: workspace, sets (boxes as faces,
balls as wireframes), trajectories with their waypoints, and each drone's narrowest tube as a
band in the ground projection. Middle: the same from above (east–north), each drone's tube
drawn around its path as the squares |p − reference|∞ ≤ tube(t) it promises. Right: over time
(dense samples), the exact robustness of each top-level conjunct's argument (φ of G[a,b] φ
or F[a,b] φ: what the conjunct takes the min or max of), with the plan's reported robustness
as a line.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: files only
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from matplotlib.patches import Circle, Rectangle  # noqa: E402

from groundstation.mission import Mission  # noqa: E402
from groundstation.planner import DENSE_FACTOR, FleetPlan  # noqa: E402
from groundstation.set_roles import ROLE_RGB, set_roles  # noqa: E402
from groundstation.stl import Spec  # noqa: E402
from groundstation.stl.exact import conjunct_robustness_over_time  # noqa: E402
from groundstation.stl.sets import Ball, Box  # noqa: E402

MAX_CONJUNCTS_DRAWN = 20  # tab20's colours, each conjunct its own


def _box_faces(box: Box) -> list[np.ndarray]:
    (x0, y0, z0), (x1, y1, z1) = box.lo, box.hi
    c = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                  [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]])
    idx = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 3, 7, 4]]
    return [c[i] for i in idx]


def draw_sets_from_above(ax, mission: Mission) -> None:
    """The mission's boxes and 3-D balls on an east–north axis, coloured by role, labelled,
    with the workspace's footprint."""
    roles = set_roles(mission)
    for name, s in mission.sets.items():
        colour = ROLE_RGB[roles[name]]
        if isinstance(s, Box) and s.dim >= 2:
            patch = Rectangle(tuple(s.lo[:2]), *(s.hi[:2] - s.lo[:2]), alpha=0.2, facecolor=colour, edgecolor=colour)
            centre = s.center[:2]
        elif isinstance(s, Ball) and s.dim >= 2:
            patch = Circle(tuple(s.center[:2]), s.radius, alpha=0.2, facecolor=colour, edgecolor=colour)
            centre = s.center[:2]
        else:
            continue
        ax.add_patch(patch)
        ax.text(*centre, f"{name}\n({roles[name]})", fontsize=7, ha="center", va="center", color=colour)
    ws = mission.workspace
    ax.add_patch(Rectangle(tuple(ws.lo[:2]), *(ws.hi[:2] - ws.lo[:2]), fill=False, edgecolor="0.6", linestyle=":"))
    ax.set_xlim(ws.lo[0], ws.hi[0])
    ax.set_ylim(ws.lo[1], ws.hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def draw_tube_from_above(ax, p: np.ndarray, tube: np.ndarray, colour, every: int = 1) -> None:
    """A tube around a path on an east–north axis: the squares |p − p_k|∞ ≤ tube_k of
    samples ``p`` (n, 3) m with ``tube`` (n,) m, every ``every``-th."""
    for (x, y), r in zip(p[::every, :2], tube[::every]):
        ax.add_patch(Rectangle((x - r, y - r), 2 * r, 2 * r, facecolor=colour, edgecolor="none", alpha=0.04))


def draw_conjuncts_over_time(ax, spec: Spec, signals: dict[str, np.ndarray], t0: float = 0.0) -> None:
    """Each top-level conjunct's argument's exact robustness over time (m), one colour each
    (the first :data:`MAX_CONJUNCTS_DRAWN`; the rest are counted in the legend)."""
    parts = conjunct_robustness_over_time(spec, signals)
    colours = plt.get_cmap("tab20").colors
    for k, (c, rho_t) in enumerate(parts[:MAX_CONJUNCTS_DRAWN]):
        label = str(c) if len(str(c)) < 50 else str(c)[:47] + "..."
        ax.plot(t0 + np.arange(rho_t.size) * spec.period, rho_t, linewidth=1, color=colours[k % 20], label=label)
    if len(parts) > MAX_CONJUNCTS_DRAWN:
        ax.plot([], [], " ", label=f"(+{len(parts) - MAX_CONJUNCTS_DRAWN} conjuncts not drawn)")
    ax.axhline(0, color="grey", linewidth=0.5)


def plot_plan(plan: FleetPlan, path: str | Path) -> None:
    """Write a PNG (or any format matplotlib knows from the suffix) of the plan."""
    m = plan.mission
    fig = plt.figure(figsize=(19, 6))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    roles = set_roles(m)
    for name, s in m.sets.items():
        colour = ROLE_RGB[roles[name]]
        if isinstance(s, Box):
            ax.add_collection3d(Poly3DCollection(_box_faces(s), alpha=0.15, facecolor=colour,
                                                 edgecolor=colour, linewidths=0.5))
            ax.text(*s.center, name, fontsize=8)
        elif isinstance(s, Ball) and s.dim == 3:
            u, v = np.mgrid[0:2 * np.pi:16j, 0:np.pi:8j]
            ax.plot_wireframe(s.center[0] + s.radius * np.cos(u) * np.sin(v),
                              s.center[1] + s.radius * np.sin(u) * np.sin(v),
                              s.center[2] + s.radius * np.cos(v), color=colour, linewidth=0.3)
    above = fig.add_subplot(1, 3, 2)
    draw_sets_from_above(above, m)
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
        above.plot(p[:, 0], p[:, 1], color=line.get_color(), label=d.id)
        above.scatter(w[:, 0], w[:, 1], s=10, color=line.get_color())
        tube_t = np.interp(t, np.arange(d.tube.size) * m.sample_period, d.tube)
        draw_tube_from_above(above, p, tube_t, line.get_color(), every=DENSE_FACTOR)
    ax.set_xlim(m.workspace.lo[0], m.workspace.hi[0])
    ax.set_ylim(m.workspace.lo[1], m.workspace.hi[1])
    ax.set_zlim(m.workspace.lo[2], m.workspace.hi[2])
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_zlabel("z up (m)")
    ax.legend(fontsize=8)
    tube = min(float(d.tube.min()) for d in plan.drones)
    ax.set_title(f"{m.name}: ρ = {plan.rho:+.3f}, tube ±{tube:.3f} m")
    above.set_title("from above: paths and their tubes")
    above.legend(fontsize=8)

    ax2 = fig.add_subplot(1, 3, 3)
    signals = {d.id: d.trajectory.sample(t)[0] for d in plan.drones}
    h = m.sample_period / DENSE_FACTOR
    draw_conjuncts_over_time(ax2, Spec.build(m.spec.formula, signals={d.id: ("x", "y", "z") for d in m.drones},
                                             sets=m.sets, period=h), signals)
    ax2.axhline(plan.rho, color="k", linestyle="--", linewidth=1, label=f"plan ρ = {plan.rho:+.3f}")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("robustness at t of each conjunct's argument (m)")
    ax2.legend(fontsize=6)
    ax2.set_title("robustness over time (dense samples)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
