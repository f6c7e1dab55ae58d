r"""Identify the vehicle's translational response and the disturbance set W from flight logs.

Per ENU axis the model of :mod:`onboard.control.model`: the acceleration setpoint u acts
after a dead time θ through a first-order lag τ on the acceleration a, against a linear
drag c::

    v̇ = a − c v,   ȧ = (u(t − θ) − a) / τ

Fitting is by *equation error* on the control period h: for each period k the velocity is
predicted from the *measured* velocity at k and the setpoints (the lag state is the
model's filter of them), and the one-step residual is

    r_k = (v_measured(k+1) − v_predicted(k+1)) / h      (m/s²)

— exactly what the controller's disturbance set must cover, since the controller predicts
from its estimate the same way. θ is searched on a 2.5 ms grid in [0, max_dead_time_s]
(whole periods of it the controller predicts over), τ, c and a constant acceleration b (a steady wind through the
drag, which would otherwise bias c) by least squares (scipy) for each θ; the best θ wins.
W is a stated quantile (default 99.9 %) of |r_k| of the model the controller flies — without
b, so the steady part stays inside W — with its maximum reported beside it, and the fit
quality as residual RMS and R² (of the measured one-step velocity change).
Using the linearity of the model, v_predicted(k+1) = e^{−c h} v(k) + f(k+1) − e^{−c h} f(k),
with f the model's response from rest to the whole log's setpoints (two ``lfilter`` passes
at 1 ms).

Logs (:func:`read_logs`): a SITL flight's output folder (each drone's ``onboard_<id>.jsonl``
setpoints with its vehicle's true-state CSV), a pair ``SETPOINTS.jsonl:STATE.csv``, or a PX4
ULog (``vehicle_local_position`` velocities with ``trajectory_setpoint`` or
``vehicle_local_position_setpoint`` accelerations, NED → ENU).
Units: seconds, metres, m/s².
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from onboard.log_rows import read_log
from wire.vehicle_model import AXIS_NAMES, AxisFit, VehicleModel

FINE_DT_S = 0.001
DEAD_TIME_STEP_S = 0.0025
MAX_DEAD_TIME_PERIODS = 10  # the controller predicts over the dead time's whole periods: a few at most
SKIP_S = 1.0  # residuals of the first second are dropped: the model's lag state starts at rest
MIN_EXCITATION_MPS2 = 0.05


class IdentifyError(ValueError):
    """Logs that cannot be identified from; the message names the file and what is wrong."""


@dataclass
class FlightLog:
    """One flight: setpoints held from each command time, and measured velocities.

    Attributes:
        t_cmd_s: (K,) command times, s (any epoch shared with t_state_s), increasing.
        u_mps2: (K, 3) ENU acceleration setpoints, each held until the next.
        t_state_s: (M,) state sample times, s. v_mps: (M, 3) ENU velocities.
        source: where it came from (for messages).
    """

    t_cmd_s: np.ndarray
    u_mps2: np.ndarray
    t_state_s: np.ndarray
    v_mps: np.ndarray
    source: str


# ----------------------------------------------------------------------------- readers
def _check(log: FlightLog) -> FlightLog:
    for name, t in (("command", log.t_cmd_s), ("state", log.t_state_s)):
        if len(t) < 10 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
            raise IdentifyError(f"{log.source}: its {name} times must be at least 10, finite and increasing")
    for name, a in (("setpoints", log.u_mps2), ("velocities", log.v_mps)):
        if not np.all(np.isfinite(a)):
            raise IdentifyError(f"{log.source}: its {name} are not all finite")
    if log.t_state_s[0] > log.t_cmd_s[0] + 1.0 or log.t_state_s[-1] < log.t_cmd_s[-1] - 1.0:
        raise IdentifyError(f"{log.source}: the state log does not cover the setpoints' time span")
    return log


def read_log_pair(setpoints: str | Path, state: str | Path) -> FlightLog:
    """An onboard service's JSON-lines log (``t`` UNIX s, ``u`` ENU m/s²) and a vehicle's true
    state CSV (``t_unix,x,y,z,vx,vy,vz,...``)."""
    setpoints, state = Path(setpoints), Path(state)
    try:
        rows = read_log(setpoints)  # the plan's periods: the acceleration setpoints
        t_cmd = np.array([r["t"] for r in rows], float)
        u = np.array([r["u"] for r in rows], float)
    except FileNotFoundError:
        raise IdentifyError(f"{setpoints}: no such setpoint log") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise IdentifyError(f"{setpoints}: not an onboard log with t and u on every line ({exc!r})") from None
    try:
        data = np.genfromtxt(state, delimiter=",", names=True, dtype=None, encoding=None)
        t_state = np.asarray(data["t_unix"], float)
        v = np.stack([np.asarray(data[c], float) for c in ("vx", "vy", "vz")], axis=1)
    except FileNotFoundError:
        raise IdentifyError(f"{state}: no such state log") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise IdentifyError(f"{state}: not a vehicle state CSV with t_unix, vx, vy, vz ({exc!r})") from None
    if u.ndim != 2 or u.shape[1] != 3:
        raise IdentifyError(f"{setpoints}: u must be three numbers on every line")
    return _check(FlightLog(t_cmd, u, t_state, v, f"{setpoints}:{state}"))


def read_sitl_flight(folder: str | Path) -> list[FlightLog]:
    """Every drone of a SITL flight's output folder (``logicflight sitl --out DIR``)."""
    folder = Path(folder)
    try:
        drones = [d["id"] for d in json.loads((folder / "plan.json").read_text())["drones"]]
    except FileNotFoundError:
        raise IdentifyError(f"{folder}: no plan.json (not a SITL flight's output folder)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise IdentifyError(f"{folder}/plan.json: unreadable ({exc!r})") from None
    return [read_log_pair(folder / f"onboard_{vid}.jsonl", folder / "vehicles" / f"vehicle{i + 1}.csv")
            for i, vid in enumerate(drones)]


def _ulog_topic(ulog, name: str):
    return next((d for d in ulog.data_list if d.name == name), None)


def read_ulog_flight(path: str | Path) -> FlightLog:
    """A PX4 ULog: ``vehicle_local_position`` (vx, vy, vz) and the acceleration setpoints of
    ``trajectory_setpoint`` (``acceleration[i]``) or ``vehicle_local_position_setpoint``
    (``acceleration[i]`` or ``acc_x/y/z``); NED → ENU, microseconds → seconds."""
    path = Path(path)
    if not path.exists():
        raise IdentifyError(f"{path}: no such ULog file")
    try:
        from pyulog import ULog

        ulog = ULog(str(path))
    except Exception as exc:  # noqa: BLE001 — pyulog raises bare Exceptions on malformed files
        raise IdentifyError(f"{path}: not a readable ULog ({exc})") from None
    pos = _ulog_topic(ulog, "vehicle_local_position")
    if pos is None:
        raise IdentifyError(f"{path}: no vehicle_local_position topic")
    setpoint = None
    for topic in ("trajectory_setpoint", "vehicle_local_position_setpoint"):
        d = _ulog_topic(ulog, topic)
        if d is None:
            continue
        for keys in (("acceleration[0]", "acceleration[1]", "acceleration[2]"), ("acc_x", "acc_y", "acc_z")):
            if all(k in d.data for k in keys):
                acc = np.stack([d.data[k] for k in keys], axis=1).astype(float)
                ok = np.all(np.isfinite(acc), axis=1)
                if ok.sum() >= 10:
                    setpoint = (d.data["timestamp"][ok] * 1e-6, acc[ok])
                    break
        if setpoint is not None:
            break
    if setpoint is None:
        raise IdentifyError(f"{path}: no acceleration setpoints (trajectory_setpoint or "
                            f"vehicle_local_position_setpoint with finite accelerations): fly in "
                            f"offboard acceleration or velocity mode to identify")
    t_cmd, acc_ned = setpoint
    v_ned = np.stack([pos.data[k] for k in ("vx", "vy", "vz")], axis=1).astype(float)
    ned_to_enu = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], float)
    return _check(FlightLog(t_cmd, acc_ned @ ned_to_enu.T, pos.data["timestamp"] * 1e-6, v_ned @ ned_to_enu.T,
                            str(path)))


def read_logs(paths: list[str | Path]) -> list[FlightLog]:
    """Logs from paths: SITL output folders, ``.ulg`` files, or ``SETPOINTS.jsonl:STATE.csv`` pairs."""
    logs: list[FlightLog] = []
    for p in paths:
        text = str(p)
        if Path(text).is_dir():
            logs += read_sitl_flight(text)
        elif text.endswith(".ulg"):
            logs.append(read_ulog_flight(text))
        elif ":" in text:
            a, b = text.rsplit(":", 1)
            logs.append(read_log_pair(a, b))
        else:
            raise IdentifyError(f"{text}: expected a SITL output folder, a .ulg file or SETPOINTS.jsonl:STATE.csv")
    if not logs:
        raise IdentifyError("no logs given")
    return logs


# ----------------------------------------------------------------------------- fitting
@dataclass
class _AxisData:
    """One log's axis on the fine grid and at the command ticks."""

    u_fine: np.ndarray  # (F,) setpoints at t0 + i dt (before any dead time)
    tick_index: np.ndarray  # (K,) fine-grid index of each tick
    v_ticks: np.ndarray  # (K,) measured velocity at the ticks
    valid: np.ndarray  # (K−1,) residuals to keep


def _axis_data(log: FlightLog, axis: int, period_s: float) -> _AxisData:
    t0 = log.t_cmd_s[0]
    ticks = t0 + period_s * np.arange(int((log.t_cmd_s[-1] - t0) / period_s) + 1)
    fine = t0 + FINE_DT_S * np.arange(int(round((ticks[-1] - t0) / FINE_DT_S)) + 1)
    held = np.clip(np.searchsorted(log.t_cmd_s, fine, side="right") - 1, 0, len(log.t_cmd_s) - 1)
    covered = (ticks >= log.t_state_s[0]) & (ticks <= log.t_state_s[-1])
    v_ticks = np.interp(ticks, log.t_state_s, log.v_mps[:, axis])
    valid = (ticks[:-1] - t0 >= SKIP_S) & covered[:-1] & covered[1:]
    return _AxisData(log.u_mps2[held, axis], np.round((ticks - t0) / FINE_DT_S).astype(int), v_ticks, valid)


def _free_response(u_fine: np.ndarray, dead_steps: int, lag_s: float, drag_per_s: float) -> np.ndarray:
    """The model's velocity from rest under u delayed by dead_steps fine steps, at 1 ms."""
    u = np.concatenate([np.full(dead_steps, u_fine[0]), u_fine[:len(u_fine) - dead_steps]]) if dead_steps else u_fine
    if lag_s > 0:
        e = np.exp(-FINE_DT_S / lag_s)
        a = lfilter([0.0, 1.0 - e], [1.0, -e], u)  # ZOH: a_{i+1} = e a_i + (1 − e) u_i
    else:
        a = u
    d = np.exp(-drag_per_s * FINE_DT_S)
    gain = (1.0 - d) / drag_per_s if drag_per_s > 1e-9 else FINE_DT_S
    return lfilter([0.0, gain], [1.0, -d], a)


def _residuals(data: list[_AxisData], dead_steps: int, lag_s: float, drag_per_s: float,
               period_s: float, bias_mps2: float = 0.0) -> np.ndarray:
    """One-step residuals (m/s²) of every log's kept periods, less a constant acceleration
    ``bias_mps2`` (a steady wind through the drag)."""
    decay = np.exp(-drag_per_s * period_s)
    gain = (1.0 - decay) / drag_per_s if drag_per_s > 1e-9 else period_s  # Δv of 1 m/s² held over h
    out = []
    for d in data:
        f = _free_response(d.u_fine, dead_steps, lag_s, drag_per_s)[d.tick_index]
        r = (d.v_ticks[1:] - decay * d.v_ticks[:-1] - (f[1:] - decay * f[:-1]) - bias_mps2 * gain) / period_s
        out.append(r[d.valid])
    return np.concatenate(out)


def fit_axis(logs: list[FlightLog], axis: int, period_s: float = 0.05, quantile: float = 0.999,
             max_dead_time_s: float = 0.15, lag: bool = True) -> AxisFit:
    """θ, τ, c and W of one axis (0 = x east, 1 = y north, 2 = z up) from the logs."""
    data = [_axis_data(log, axis, period_s) for log in logs]
    if sum(int(d.valid.sum()) for d in data) < 20:
        raise IdentifyError(f"axis {AXIS_NAMES[axis]}: fewer than 20 control periods after the first "
                            f"{SKIP_S:g} s of each log; fly longer")
    excitation = np.std(np.concatenate([d.u_fine for d in data]))
    if excitation < MIN_EXCITATION_MPS2:
        raise IdentifyError(f"axis {AXIS_NAMES[axis]}: the setpoints barely move (σ {excitation:.3f} m/s² < "
                            f"{MIN_EXCITATION_MPS2} m/s²); fly a trajectory that accelerates on every axis")
    best = None
    for dead_steps in np.unique(np.round(np.arange(0.0, max_dead_time_s + 1e-12, DEAD_TIME_STEP_S) / FINE_DT_S)).astype(int):
        if lag:
            fit = least_squares(lambda x: _residuals(data, dead_steps, x[0], x[1], period_s, x[2]), [0.08, 0.1, 0.0],
                                bounds=([0.002, 0.0, -5.0], [2.0, 5.0, 5.0]), x_scale=[0.05, 0.1, 0.1])
            lag_s, drag, bias = float(fit.x[0]), float(fit.x[1]), float(fit.x[2])
        else:
            fit = least_squares(lambda x: _residuals(data, dead_steps, 0.0, x[0], period_s, x[1]), [0.1, 0.0],
                                bounds=([0.0, -5.0], [5.0, 5.0]))
            lag_s, drag, bias = 0.0, float(fit.x[0]), float(fit.x[1])
        cost = float(np.sum(fit.fun ** 2))
        if best is None or cost < best[0]:
            best = (cost, dead_steps * FINE_DT_S, lag_s, drag, bias)
    _, dead, lag_s, drag, bias = best
    # W is of the model the controller flies, which has no bias: the steady part stays in it
    r = _residuals(data, int(round(dead / FINE_DT_S)), lag_s, drag, period_s)
    r_compensated = _residuals(data, int(round(dead / FINE_DT_S)), lag_s, drag, period_s, bias)
    dv = np.concatenate([np.diff(d.v_ticks)[d.valid] for d in data]) / period_s
    r2 = 1.0 - float(np.sum(r ** 2) / max(np.sum((dv - dv.mean()) ** 2), 1e-12))
    return AxisFit(dead_time_s=round(dead, 6), lag_s=lag_s, drag_per_s=drag, bias_mps2=bias,
                   w_mps2=float(np.quantile(np.abs(r), quantile)), residual_max_mps2=float(np.abs(r).max()),
                   w_compensated_mps2=float(np.quantile(np.abs(r_compensated), quantile)),
                   residual_rms_mps2=float(np.sqrt(np.mean(r ** 2))), r2=r2, samples=int(len(r)))


def identify(logs: list[FlightLog], period_s: float = 0.05, quantile: float = 0.999,
             max_dead_time_s: float = 0.15, lag: bool = True, source: str = "") -> VehicleModel:
    """The vehicle model of all three axes (see the module docstring)."""
    if not 0 < quantile <= 1:
        raise IdentifyError(f"quantile must lie in (0, 1], got {quantile}")
    if not 0 <= max_dead_time_s <= MAX_DEAD_TIME_PERIODS * period_s:
        raise IdentifyError(f"max_dead_time_s must lie in [0, {MAX_DEAD_TIME_PERIODS} periods = "
                            f"{MAX_DEAD_TIME_PERIODS * period_s:g} s], got {max_dead_time_s}")
    axes = {name: fit_axis(logs, i, period_s, quantile, max_dead_time_s, lag) for i, name in enumerate(AXIS_NAMES)}
    return VehicleModel(source=source or ", ".join(log.source for log in logs), control_period_s=period_s,
                        w_quantile=quantile, axes=axes)


def format_model(model: VehicleModel) -> str:
    """The fit as a small table (one row per axis)."""
    lines = [f"{'axis':>4s} {'dead time':>10s} {'lag':>8s} {'drag':>7s} {'bias':>10s} {'W':>9s} {'max':>9s} "
             f"{'RMS':>9s} {'R²':>6s} {'periods':>7s} {'W − bias':>9s}"]
    for name in AXIS_NAMES:
        a = model.axes[name]
        lines.append(f"{name:>4s} {a.dead_time_s * 1e3:8.1f}ms {a.lag_s * 1e3:6.1f}ms {a.drag_per_s:5.3f}/s "
                     f"{a.bias_mps2:+6.3f}m/s² {a.w_mps2:5.3f}m/s² {a.residual_max_mps2:5.3f}m/s² {a.residual_rms_mps2:5.3f}m/s² "
                     f"{a.r2:6.3f} {a.samples:7d} "
                     + ("        -" if a.w_compensated_mps2 is None else f"{a.w_compensated_mps2:5.3f}m/s²"))
    lines.append(f"W = the {100 * model.w_quantile:g} % quantile of |one-step residual| at h = "
                 f"{model.control_period_s:g} s; W − bias: of the residual less the bias (a law that cancels it)")
    return "\n".join(lines)


def plot_fit(logs: list[FlightLog], model: VehicleModel, path: str | Path) -> None:
    """Measured vs predicted one-step velocity change per axis, and the residuals' histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = model.control_period_s
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), gridspec_kw={"width_ratios": [3, 1]})
    for i, name in enumerate(AXIS_NAMES):
        a = model.axes[name]
        data = [_axis_data(log, i, h) for log in logs]
        r = _residuals(data, int(round(a.dead_time_s / FINE_DT_S)), a.lag_s, a.drag_per_s, h)
        dv = np.concatenate([np.diff(d.v_ticks)[d.valid] for d in data]) / h
        axes[i, 0].plot(dv, lw=0.8, label="measured Δv/h")
        axes[i, 0].plot(dv - r, lw=0.8, label="model")
        axes[i, 0].set_ylabel(f"{name}: m/s²")
        axes[i, 1].hist(r, bins=40)
        axes[i, 1].axvline(a.w_mps2, color="k", ls="--")
        axes[i, 1].axvline(-a.w_mps2, color="k", ls="--")
        axes[i, 0].set_title(f"θ {a.dead_time_s * 1e3:.1f} ms, τ {a.lag_s * 1e3:.0f} ms, c {a.drag_per_s:.3f}/s, "
                             f"R² {a.r2:.3f}", fontsize=9)
    axes[0, 0].legend(fontsize=8)
    axes[2, 0].set_xlabel("control period")
    axes[2, 1].set_xlabel("residual m/s² (W dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
