"""The ``logicflight`` command line: one subcommand per job.

Exit codes: 0 success (for ``check``: the trace satisfies the spec), 1 a computed "no"
(the trace violates the spec, the plan does not satisfy), 2 bad input (the message says
which file, line or field and what was expected).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(
    name="logicflight",
    help="STL mission planning and contract-driven flight for MAVLink fleets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def _load_spec_text(spec: str, sets_file: Optional[Path]) -> tuple[str, dict]:
    """SPEC is formula text, a text file holding a formula, or a YAML file with spec/sets."""
    from groundstation.stl import set_from_dict

    sets: dict = {}
    text = spec
    path = Path(spec)
    if len(spec) < 4096 and path.is_file():
        if path.suffix in (".yaml", ".yml"):
            doc = _read_yaml(path)
            if "spec" not in doc:
                _fail(f"{path}: no 'spec' key (the STL formula)")
            text = str(doc["spec"])
            sets.update(_sets_from(doc.get("sets", {}), path, set_from_dict))
        else:
            text = path.read_text()
    if sets_file is not None:
        sets.update(_sets_from(_read_yaml(sets_file).get("sets", {}), sets_file, set_from_dict))
    return text, sets


def _read_yaml(path: Path) -> dict:
    import yaml

    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as e:
        _fail(f"{path}: cannot read ({e.strerror})")
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        _fail(f"{path}:{where}: not valid YAML ({getattr(e, 'problem', e)})")
    if not isinstance(doc, dict):
        _fail(f"{path}: expected a mapping at the top level")
    return doc


def _sets_from(raw, path: Path, set_from_dict) -> dict:
    if not isinstance(raw, dict):
        _fail(f"{path}: 'sets' must map set names to set definitions")
    out = {}
    for name, body in raw.items():
        try:
            out[str(name)] = set_from_dict(body)
        except ValueError as e:
            _fail(f"{path}: sets.{name}: {e}")
    return out


@app.command()
def check(
    spec: str = typer.Argument(..., help="STL formula, or a file: formula text, or YAML with 'spec' and 'sets'."),
    trace: Path = typer.Argument(..., help="CSV with a 't' column (s) and <signal>.<component> columns."),
    sets: Optional[Path] = typer.Option(None, "--sets", help="YAML file with a 'sets' mapping."),
) -> None:
    """Print the exact robustness of a logged trace and the sub-formula that decides it.

    Example: logicflight check "G[0,6] dist(d1, d2) >= 0.2" flight.csv
    """
    from groundstation.stl import Spec, STLSyntaxError, SpecError
    from groundstation.stl.exact import explain
    from groundstation.stl.trace import TraceError, read_csv

    try:
        text, set_map = _load_spec_text(spec, sets)
        tr = read_csv(trace)
        compiled = Spec.build(text, signals=tr.components, sets=set_map, period=tr.period)
        rho = compiled.robustness(tr.signals)
        chain = explain(compiled, tr.signals)
    except (STLSyntaxError, SpecError) as e:
        _fail(f"spec: {e}")
    except (TraceError, ValueError) as e:
        _fail(str(e))
    verdict = "satisfied" if rho > 0 else "VIOLATED"
    typer.echo(f"robustness: {rho:.6g}  ({verdict})")
    typer.echo(f"trace: {tr.signals[next(iter(tr.signals))].shape[0]} samples every {tr.period:g} s")
    typer.echo("decided by:")
    for step in chain:
        typer.echo(f"  t = {tr.t0 + step.time_s:8.3f} s  ρ = {step.value:+.6g}  {step.formula}")
    raise typer.Exit(0 if rho > 0 else 1)


@app.command()
def demo(
    steps: int = typer.Option(20, "--steps", "-N", min=1, help="Horizon N of the example (steps of 1 s)."),
    mode: str = typer.Option("R", "--mode", help="R: maximise robustness; B: stop once satisfied."),
) -> None:
    """Plan the built-in reach-avoid example (dissertation Example 4) and print the result.

    This grows into the full SITL fleet demo as the onboard and SITL parts land.
    """
    import numpy as np

    from groundstation.examples import REACH_AVOID_OPTIMUM, example4
    from groundstation.smooth_operator import SmoothOperator

    if mode not in ("R", "B"):
        _fail(f"--mode must be R or B, got {mode!r}")
    spec, system = example4(steps)
    typer.echo(f"spec: {spec.formula}")
    typer.echo(f"system: {system.name}, x0 = (-2, -2), N = {steps}")
    solver = SmoothOperator(spec, system, steps, mode=mode)
    result = solver.solve(np.array([-2.0, -2.0]))
    typer.echo(result.summary())
    typer.echo(f"optimum of this problem: ρ* = {REACH_AVOID_OPTIMUM}")
    typer.echo("trajectory (x, y) m:")
    for k in range(0, steps + 1, max(1, steps // 10)):
        typer.echo(f"  t = {k:3d} s  ({result.x[k, 0]:+.3f}, {result.x[k, 1]:+.3f})")
    raise typer.Exit(0 if result.satisfied else 1)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
