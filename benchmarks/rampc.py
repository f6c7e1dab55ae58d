"""Benchmark: contract-driven MPC — decision time, and closed-loop tracking against baselines.

    python benchmarks/rampc.py [--quick] [--runs 20] [--contracts PATH] [--json PATH]

1. Decision time per control period: RAMPC with every setting of the table solved
   (published SVO table: 4 settings), horizon 20, 3 axes, flying the hourglass on the
   plant below; median and p99 over all periods of 3 flights (this process alone). Then
   the same with pruning (the default: settings that cannot win are not solved).
2. Closed loop: the hourglass (1 m altitude, 14 s), the spiral (17 s) and the window pass
   (back and forth through a window whose tube narrows to 0.11 m between 0.35 m stretches,
   24 s) of ``sitl/references.py`` flown by RAMPC, SAMPC (ζ = 0.82) and the fixed-setting
   robust MPC in every setting, α ∈ {0, 0.01, 0.1, 1, 10} per W, ``--runs`` seeded runs each, on
   ``sitl.closed_loop.LagDragPlant`` (first-order attitude lag 0.05 s the controller does
   not model, drag 0.1/s, OU wind σ 0.08 m/s²; 1 ms sub-steps). Per frame the estimate's
   position error is Gaussian with the contract's σ (not truncated: ε is a 90th percentile,
   so errors beyond it happen), the velocity error σ 0.02 m/s, and 1 % of the frames miss
   their deadline (no estimate that period).

Columns: J = mean squared position error ‖p − r‖² over the flight (m², mean over runs);
energy = Σ power × CPU time of the frames (J; CPU s when the table has no power);
tube violation = the largest ‖p − r‖∞ − tube over all runs (≤ 0: never left); the share
of frames per setting; fallbacks (soft/brake decisions, all runs). The fixed-setting
baseline ignores α (its cost term is a constant), so it is flown once and compared with
every α. RAMPC vs best fixed: J ratio against the fixed setting with the lowest J, and
energy ratio against it. bound/mRPI: the largest position half-width of the controller's
online deviation bound over the flight, over the minimal robust positively invariant set's
of the setting it flew (the exact infinite sum, ``SettingIngredients.minimal_rpi_pos``):
how much the bound used is wider than the tightest possible (≥ 1). Per reference, the
least energy ratio any time-share of the fixed settings reaches at J ≤ 1.05 × best
(:func:`share_floor_energy`): what "co-design" could at most save if each setting's J and
energy accrued uniformly. JSON rows:
{"controller", "reference", "alpha", "J", "energy_j", "tube_violation_m", "decision_ms_p99",
"bound_to_mrpi"} (+ "setting_share", "fallbacks").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only spin
# benchmarks/wire.py is named like the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from onboard.control.config import ControllerConfig  # noqa: E402
from onboard.control.rampc import ContractMPC  # noqa: E402
from sitl.closed_loop import EstimatorModel, LagDragPlant, simulate  # noqa: E402
from sitl.references import hourglass, spiral, window_pass  # noqa: E402
from wire.contracts import published_svo_table, read_contracts  # noqa: E402

ALPHAS = (0.0, 0.01, 0.1, 1.0, 10.0)
REFERENCES = {"hourglass": hourglass, "spiral": spiral, "window": window_pass}
ESTIMATOR = EstimatorModel(truncate=False, velocity_sigma_mps=0.02, miss_rate=0.01)
J_WITHIN = 1.05  # the target: RAMPC's J within 5 % of the best fixed setting's (at ≤ 0.7 × its energy)


def share_floor_energy(j_ratio: list[float], e_ratio: list[float], j_within: float) -> float:
    """The least energy ratio that any time-share of the fixed settings reaches with a J ratio
    at most ``j_within``, were J and energy to accrue at each setting's uniform rate: the LP
    min Σ s_i e_i over s ≥ 0, Σ s_i = 1, Σ s_i j_i ≤ j_within (nan when none does). A
    controller whose choice of setting does not change where the J of a setting comes from
    cannot beat it by much; one that does (estimation error that matters in some parts of the
    reference only) can."""
    from scipy.optimize import linprog

    n = len(j_ratio)
    res = linprog(e_ratio, A_ub=[j_ratio], b_ub=[j_within], A_eq=[[1.0] * n], b_eq=[1.0], bounds=[(0, None)] * n,
                  method="highs")
    return float(res.fun) if res.status == 0 else float("nan")


def _table(path: str | None):
    return published_svo_table() if path is None else read_contracts(path)


def fly(args: tuple) -> dict:
    """One seeded flight: (contracts path, reference, controller kind, alpha, seed) → metrics."""
    contracts, ref_name, kind, alpha, seed = args
    table = _table(contracts)
    cfg = ControllerConfig(alpha=alpha, policy="chance" if kind == "sampc" else "robust", risk_zeta=0.82,
                           prune=False)  # every setting solved, so "dec p99" is the full decision
    only = kind.split(":", 1)[1] if kind.startswith("fixed:") else None
    ctl = ContractMPC(table, cfg, only=only)
    rng = np.random.default_rng(1000 + seed)
    ratios = []
    step = ctl.step

    def recorded(*a, **k):  # the online bound's position half-width against the flown setting's mRPI
        d = step(*a, **k)
        if cfg.policy == "robust":  # SAMPC's bound is a Gaussian quantile, not a set
            ratios.append(float(ctl.dev.half_widths()[:, 0].max() / ctl.ings[ctl.sigma].minimal_rpi_pos.max()))
        return d

    ctl.step = recorded
    res = simulate(ctl, REFERENCES[ref_name](), LagDragPlant(rng), rng, ESTIMATOR)
    energy = res.energy_j if np.isfinite(res.energy_j) else res.cpu_s
    return {"J": res.tracking_cost_m2, "energy": energy, "violation": res.tube_violation_m,
            "share": res.setting_share, "fallbacks": res.fallbacks,
            "decision_s": res.decision_s.tolist(), "bound_to_mrpi": max(ratios, default=float("nan"))}


def decision_time(contracts: str | None, flights: int, prune: bool) -> tuple[float, float, int]:
    table = _table(contracts)
    times = []
    for seed in range(flights):
        ctl = ContractMPC(table, ControllerConfig(prune=prune))
        rng = np.random.default_rng(seed)
        res = simulate(ctl, hourglass(), LagDragPlant(rng), rng, ESTIMATOR)
        times += res.decision_s.tolist()
        solved = sum(ctl.admissible)
    t = np.array(times) * 1e3
    return float(np.median(t)), float(np.percentile(t, 99)), solved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 runs, α ∈ {0, 1}, hourglass and window only")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--contracts", help="a contract table (default: the published SVO table)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    runs = 3 if args.quick else args.runs
    alphas = (0.0, 1.0) if args.quick else ALPHAS
    refs = ["hourglass", "window"] if args.quick else list(REFERENCES)
    table = _table(args.contracts)
    settings = [s.setting for s in table.admissible()]

    med, p99, solved = decision_time(args.contracts, 1 if args.quick else 3, prune=False)
    print(f"decision time per period, all {solved} settings solved (N = 20, 3 axes): "
          f"median {med:.3f} ms, p99 {p99:.3f} ms   (targets ≤ 1 ms, ≤ 3 ms)")
    med_pruned, p99_pruned, _ = decision_time(args.contracts, 1 if args.quick else 3, prune=True)
    print(f"decision time per period, pruned (the same choices): median {med_pruned:.3f} ms, "
          f"p99 {p99_pruned:.3f} ms")

    jobs = []
    for ref in refs:
        for kind in ("rampc", "sampc"):
            jobs += [(args.contracts, ref, kind, a, s) for a in alphas for s in range(runs)]
        jobs += [(args.contracts, ref, f"fixed:{name}", 0.0, s) for name in settings for s in range(runs)]
    started = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(fly, jobs, chunksize=4))
    wall = time.perf_counter() - started

    groups: dict[tuple, list[dict]] = {}
    for job, res in zip(jobs, results):
        groups.setdefault((job[1], job[2], job[3]), []).append(res)

    def summary(key):
        rs = groups[key]
        share: dict[str, float] = {}
        for r in rs:
            for k, v in r["share"].items():
                share[k] = share.get(k, 0.0) + v / len(rs)
        dec = np.concatenate([r["decision_s"] for r in rs]) * 1e3
        return {"J": float(np.mean([r["J"] for r in rs])), "energy": float(np.mean([r["energy"] for r in rs])),
                "violation": float(max(r["violation"] for r in rs)), "share": share,
                "fallbacks": int(sum(r["fallbacks"] for r in rs)),
                "bound_to_mrpi": float(max(r["bound_to_mrpi"] for r in rs)),
                "decision_ms_p99": float(np.percentile(dec, 99)) if len(dec) else float("nan")}

    rows = []
    unit = "J" if all(s.power_w is not None for s in table.settings) else "CPU s"
    print(f"\nclosed loop: {runs} runs each, {len(jobs)} flights in {wall:.0f} s; J in 1e-4 m², energy in {unit}")
    print(f"{'reference':10s} {'controller':11s} {'alpha':>6s} {'J':>7s} {'energy':>8s} {'viol m':>7s} "
          f"{'fb':>3s} {'dec p99':>8s}  {'J/best':>6s} {'E/best':>6s} {'bound/mRPI':>10s}  share")
    for ref in refs:
        fixed = {name: summary((ref, f"fixed:{name}", 0.0)) for name in settings}
        best_name = min(fixed, key=lambda n: fixed[n]["J"])
        best = fixed[best_name]
        entries = [(f"fixed:{n}", None, fixed[n]) for n in settings]
        entries += [(kind, a, summary((ref, kind, a))) for kind in ("rampc", "sampc") for a in alphas]
        for kind, alpha, s in entries:
            share = " ".join(f"{k}:{v:.2f}" for k, v in sorted(s["share"].items(), key=lambda kv: settings.index(kv[0])))
            a_txt = "any" if alpha is None else f"{alpha:g}"
            print(f"{ref:10s} {kind:11s} {a_txt:>6s} {s['J'] * 1e4:7.2f} {s['energy']:8.3f} {s['violation']:7.3f} "
                  f"{s['fallbacks']:3d} {s['decision_ms_p99']:7.2f}ms  {s['J'] / best['J']:6.3f} "
                  f"{s['energy'] / best['energy']:6.3f} {s['bound_to_mrpi']:10.2f}  {share}")
            for a in (alphas if alpha is None else (alpha,)):
                rows.append({"controller": kind, "reference": ref, "alpha": a, "J": s["J"],
                             "energy_j": s["energy"], "tube_violation_m": s["violation"],
                             "decision_ms_p99": s["decision_ms_p99"], "setting_share": s["share"],
                             "fallbacks": s["fallbacks"], "bound_to_mrpi": s["bound_to_mrpi"]})
        print(f"{'':10s} best fixed setting by J: {best_name}")
        floor = share_floor_energy([fixed[n]["J"] / best["J"] for n in settings],
                                   [fixed[n]["energy"] / best["energy"] for n in settings], J_WITHIN)
        print(f"{'':10s} least E/best of any time-share of the fixed settings at J/best ≤ {J_WITHIN:g}: {floor:.3f}")
        rows.append({"controller": "time-share of fixed settings", "reference": ref, "alpha": float("nan"),
                     "J": float("nan"), "energy_j": float("nan"), "tube_violation_m": float("nan"),
                     "decision_ms_p99": float("nan"), "energy_floor_at_j_within": floor, "j_within": J_WITHIN})
    rows.append({"controller": "rampc", "reference": "decision-time", "alpha": 0.0, "J": float("nan"),
                 "energy_j": float("nan"), "tube_violation_m": float("nan"), "decision_ms_p99": p99,
                 "decision_ms_median": med, "settings_solved": solved,
                 "pruned_decision_ms_median": med_pruned, "pruned_decision_ms_p99": p99_pruned})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    sys.exit(main())
