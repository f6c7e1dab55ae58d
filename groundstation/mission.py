"""Mission files: YAML, validated into a typed :class:`Mission` with errors that name the
file, the key path and what was expected.

Example (all keys; ``origin``, ``separation``, ``tube``, ``sysid`` and per-drone ``limits`` and
``tube`` optional)::

    name: reach-avoid-4
    frame: enu                      # metres, x east, y north, z up
    origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
    period: 1.0                     # waypoint period T, s
    sample_rate: 20                 # Hz, samples per second for robustness and references
    horizon: 6.0                    # s
    workspace: {min: [-2, -2, 0], max: [2, 2, 2]}
    limits: {v_max: 0.751, a_max: 1.0}   # per axis; a drone may override
    separation: 0.2                 # m: forall d, e: G[0,horizon] dist(d, e) >= 0.2
    tube: {min: 0.1}                # m: least tube half-width (a drone may override)
    trajectory: free-velocity       # or stop-and-go
    sets:
      unsafe: {box: {min: [-1, -1, 0], max: [1, 1, 1.5]}}
      goal:   {box: {min: [1.5, 1.5, 0.5], max: [2, 2, 1]}}
    drones:
      - {id: d1, start: [-1.5, -1.5, 1.75]}            # sysid defaults to 1, 2, ...
      - {id: d2, sysid: 7, start: [-1.8, 0.5, 1.75], limits: {v_max: 0.5}}
    spec: |
      forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)
"""

from __future__ import annotations

import math
import re
import typing
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from groundstation.stl import (
    Always, And, Distance, Forall, Formula, STLSyntaxError, Spec, SpecError, parse,
)
from groundstation.stl.sets import Box, Set, set_from_dict
from groundstation.stl.spec import did_you_mean
from wire.validation import YAMLInputError, load_yaml_file, size_limit

DRONE_ID = r"^[A-Za-z_][A-Za-z0-9_]*$"
POSITION = ("x", "y", "z")


class MissionError(ValueError):
    """A mission that cannot be used; the message names the file, key path and problem."""


MAX_DRONES = 255  # MAVLink system ids 1..255
MAX_SAMPLES = size_limit("MAX_SAMPLES", 20_000)  # samples of one drone's plan (horizon × sample_rate)
MAX_WAYPOINTS = size_limit("MAX_WAYPOINTS", 2_000)  # waypoint periods of the horizon
MAX_PAIR_SAMPLES = size_limit("MAX_PAIR_SAMPLES", 1_000_000)  # separation: drone pairs × samples


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # numbers are finite


class Origin(_Strict):
    lat: float = Field(ge=-90, le=90, description="degrees")
    lon: float = Field(ge=-180, le=180, description="degrees")
    alt: float = Field(description="metres above mean sea level")


class Limits(_Strict):
    v_max: float = Field(gt=0, description="per-axis speed limit, m/s")
    a_max: float = Field(gt=0, description="per-axis acceleration limit, m/s²")


class LimitsOverride(_Strict):
    v_max: float | None = Field(default=None, gt=0)
    a_max: float | None = Field(default=None, gt=0)


class Workspace(_Strict):
    min: tuple[float, float, float]
    max: tuple[float, float, float]


class TubeFloor(_Strict):
    min: float = Field(ge=0, le=10, allow_inf_nan=False,
                       description="least tube half-width, m (room for the onboard controller)")


class DroneConfig(_Strict):
    id: str = Field(pattern=DRONE_ID, description="letters, digits and '_'")
    start: tuple[float, float, float]
    sysid: int | None = Field(default=None, ge=1, le=255, description="MAVLink system id")
    limits: LimitsOverride | None = None
    tube: TubeFloor | None = None


class MissionFile(_Strict):
    """The file as written (before cross-field checks)."""

    name: str = "mission"
    frame: Literal["enu"] = "enu"
    origin: Origin | None = None
    period: float = Field(gt=0, description="waypoint period T, s")
    sample_rate: float = Field(default=20.0, gt=0, description="Hz")
    horizon: float = Field(gt=0, description="s")
    workspace: Workspace
    limits: Limits
    separation: float | None = Field(default=None, ge=0, description="m")
    tube: TubeFloor | None = None
    trajectory: Literal["free-velocity", "stop-and-go"] = "free-velocity"
    sets: dict[str, dict] = Field(default_factory=dict)
    drones: list[DroneConfig] = Field(min_length=1, max_length=MAX_DRONES)
    spec: str

    @field_validator("sets")
    @classmethod
    def _set_names(cls, v: dict) -> dict:
        for name in v:
            if not re.match(DRONE_ID, str(name)):
                raise ValueError(f"set name {name!r} must be letters, digits and '_'")
        return v


class Drone(BaseModel):
    """One drone of a validated mission."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)
    id: str
    sysid: int
    start: np.ndarray
    v_max: float
    a_max: float
    tube_min_m: float = 0.0  # least tube half-width the planner must leave this drone


class Mission(BaseModel):
    """A validated mission: everything the planner needs, units in metres and seconds."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)
    name: str
    source: str
    origin: Origin | None
    period: float
    sample_period: float
    horizon: float
    workspace: Box
    trajectory: str
    sets: dict[str, Set]
    drones: list[Drone]
    separation: float | None
    spec_text: str  # the spec as written
    formula: Formula  # with the separation shorthand added, before grounding
    spec: Spec

    @property
    def n_waypoints(self) -> int:
        """Segments K = horizon / period (waypoints 0..K)."""
        return round(self.horizon / self.period)

    @property
    def samples_per_segment(self) -> int:
        return round(self.period / self.sample_period)

    @property
    def drone_ids(self) -> list[str]:
        return [d.id for d in self.drones]


def _multiple(a: float, b: float) -> bool:
    """a is a whole multiple (≥ 1) of b."""
    ratio = a / b
    if not math.isfinite(ratio) or ratio > 1e12:
        return False
    n = round(ratio)
    return n >= 1 and abs(n * b - a) <= 1e-9 * max(1.0, a)


def _keys_at(loc: tuple) -> list[str]:
    """The keys a mission may have at ``loc`` (a pydantic error location without its last
    part: ``("workspace",)``, ``("drones", 0)``); every mission key where it is not a model."""
    model: type[BaseModel] | None = MissionFile
    for part in loc:
        if isinstance(part, int):
            continue  # a list index: the list's items are the model already
        field = model.model_fields.get(part)
        model = None if field is None else _model_in(field.annotation)
        if model is None:
            return MISSION_KEYS
    return sorted(model.model_fields)


def _model_in(annotation) -> type[BaseModel] | None:
    """The pydantic model a field holds (``X``, ``X | None``, ``list[X]``), else None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return next((m for m in map(_model_in, typing.get_args(annotation)) if m is not None), None)


MISSION_KEYS = sorted({name for model in (MissionFile, DroneConfig, Limits, LimitsOverride, Workspace, TubeFloor, Origin)
                       for name in model.model_fields})


def _format_validation(source: str, err: ValidationError) -> str:
    """One line per problem; a key not allowed is matched against the keys missing beside it
    (a misspelt required key), else against the keys allowed where it is."""
    errors = err.errors()
    missing = {tuple(e["loc"][:-1]): [] for e in errors}
    for e in errors:
        if e["type"] == "missing":
            missing[tuple(e["loc"][:-1])].append(str(e["loc"][-1]))
    lines = []
    for e in errors:
        path = ".".join(str(p) for p in e["loc"]) or "(top level)"
        got = e.get("input")
        got_text = "" if e["type"] == "missing" else f" (got {got!r})"
        hint = ""
        if e["type"] == "extra_forbidden":
            key = str(e["loc"][-1])
            hint = did_you_mean(key, missing[tuple(e["loc"][:-1])]) or did_you_mean(key, _keys_at(e["loc"][:-1]))
        lines.append(f"{source}: {path}: {e['msg']}{got_text}{hint}")
    return "\n".join(lines)


def mission_from_dict(doc: object, source: str = "<mission>",
                      spec_at: tuple[int, int] | None = None) -> Mission:
    """Validate a parsed mission document; raises MissionError listing every problem found.
    ``spec_at``: (line, column), 1-based, of the spec text's first character in the source
    file, so that a syntax error in the spec names the file's line (default: the spec's own)."""
    if not isinstance(doc, dict):
        raise MissionError(f"{source}: expected a mapping of mission keys at the top level")
    try:
        raw = MissionFile.model_validate(doc)
    except ValidationError as e:
        raise MissionError(_format_validation(source, e)) from None
    problems: list[str] = []

    def problem(path: str, msg: str) -> None:
        problems.append(f"{source}: {path}: {msg}")

    sample_period = 1.0 / raw.sample_rate
    samples = raw.horizon * raw.sample_rate
    pairs = len(raw.drones) * (len(raw.drones) - 1) // 2 if raw.separation is not None else 0
    for what, value, limit, name in (
            ("horizon × sample_rate", samples, MAX_SAMPLES, "MAX_SAMPLES"),
            ("horizon / period", raw.horizon / raw.period, MAX_WAYPOINTS, "MAX_WAYPOINTS"),
            ("drone pairs kept apart × samples", pairs * samples, MAX_PAIR_SAMPLES, "MAX_PAIR_SAMPLES")):
        if value > limit:
            raise MissionError(f"{source}: {what} is {value:.6g}, more than the limit {limit} "
                               f"(raise it with the environment variable LOGICFLIGHT_{name})")
    if not _multiple(raw.period, sample_period):
        problem("period", f"{raw.period:g} s must be a whole number of samples at {raw.sample_rate:g} Hz")
    if not _multiple(raw.horizon, raw.period):
        problem("horizon", f"{raw.horizon:g} s must be a whole number of periods of {raw.period:g} s")
    try:
        workspace = Box(raw.workspace.min, raw.workspace.max)
    except ValueError as e:
        problem("workspace", str(e))
        workspace = None
    sets: dict[str, Set] = {}
    for name, body in raw.sets.items():
        try:
            sets[name] = set_from_dict(body)
        except ValueError as e:
            problem(f"sets.{name}", str(e))
            continue
        if sets[name].dim != 3:
            problem(f"sets.{name}", f"sets are 3-D (x, y, z in metres), this one is {sets[name].dim}-D")
    drones, seen_ids, seen_sysids = [], set(), set()
    for i, d in enumerate(raw.drones):
        if d.id in seen_ids:
            problem(f"drones.{i}.id", f"duplicate drone id {d.id!r}")
        if d.id in sets:
            problem(f"drones.{i}.id", f"drone id {d.id!r} is also a set name")
        seen_ids.add(d.id)
        sysid = d.sysid if d.sysid is not None else i + 1
        if sysid in seen_sysids:
            problem(f"drones.{i}.sysid", f"MAVLink system id {sysid} is used twice")
        seen_sysids.add(sysid)
        start = np.array(d.start, dtype=float)
        if workspace is not None and workspace.margin(start) < 0:
            problem(f"drones.{i}.start", f"{start.tolist()} is outside the workspace")
        over = d.limits or LimitsOverride()
        floor = d.tube or raw.tube
        drones.append(Drone(id=d.id, sysid=sysid, start=start,
                            v_max=over.v_max or raw.limits.v_max, a_max=over.a_max or raw.limits.a_max,
                            tube_min_m=floor.min if floor else 0.0))
    spec_text = raw.spec.strip()
    spec = formula = None
    if not problems:
        try:
            formula = parse(spec_text)
            if raw.separation is not None and len(drones) > 1:
                separation = Forall(("d", "e"), Always(0.0, raw.horizon,
                                                       Distance("d", "e", ">=", raw.separation)))
                formula = And((formula, separation))
            spec = Spec.build(formula, signals={d.id: POSITION for d in drones}, sets=sets,
                              period=sample_period)
        except STLSyntaxError as e:
            problem("spec", _in_file(e, spec_at))
        except SpecError as e:
            problem("spec", str(e))
        else:
            if spec.horizon_steps * sample_period > raw.horizon + 1e-9:
                problem("spec", f"the formula looks {spec.horizon_steps * sample_period:g} s ahead, "
                                f"past the mission horizon of {raw.horizon:g} s")
    if problems:
        raise MissionError("\n".join(problems))
    return Mission(
        name=raw.name, source=source, origin=raw.origin, period=raw.period,
        sample_period=sample_period, horizon=raw.horizon, workspace=workspace,
        trajectory=raw.trajectory, sets=sets, drones=drones, separation=raw.separation,
        spec_text=spec_text, formula=formula, spec=spec,
    )


def _in_file(e: STLSyntaxError, spec_at: tuple[int, int] | None) -> str:
    """The syntax error with its line and column in the file (``spec_at``: :func:`_spec_position`)."""
    if spec_at is None:
        return str(e)
    line, column = spec_at
    detail = str(e).split(": ", 1)[1]  # after "line L, column C"
    return f"line {line + e.line - 1}, column {column + e.column - 1}: {detail}"


def _spec_position(text: str) -> tuple[int, int] | None:
    """(line, column), 1-based, of the first character of the top-level ``spec`` text in a
    mission file, as the parser sees it (blank lines before it skipped); every line of a ``|``
    block shares that column. None where it cannot be told (a folded ``>`` block, a
    multi-line plain or quoted scalar: their lines are joined)."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    value = next((v for k, v in getattr(root, "value", []) if isinstance(root, yaml.MappingNode)
                  and isinstance(k, yaml.ScalarNode) and k.value == "spec"), None)
    if not isinstance(value, yaml.ScalarNode):
        return None
    if value.style is None and value.start_mark.line == value.end_mark.line:
        return value.start_mark.line + 1, value.start_mark.column + 1
    if value.style != "|":
        return None
    lines = text.split("\n")
    i = value.start_mark.line + 1  # the line after the block indicator
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        return None
    return i + 1, len(lines[i]) - len(lines[i].lstrip()) + 1


def load_mission(path: str | Path, drones: int | None = None) -> Mission:
    """Read and validate a mission YAML file; ``drones`` = N keeps only its first N drones
    (the spec's ``forall`` then ranges over those)."""
    path = Path(path)
    try:
        doc = load_yaml_file(path)
    except OSError as e:
        raise MissionError(f"{path}: cannot read ({e.strerror})") from None
    except YAMLInputError as e:
        raise MissionError(str(e)) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise MissionError(f"{path}: {where}not valid YAML ({getattr(e, 'problem', e)})") from None
    if drones is not None:
        listed = doc.get("drones") if isinstance(doc, dict) else None
        if not isinstance(listed, list) or not 1 <= drones <= len(listed):
            raise MissionError(f"{path}: drones: cannot keep the first {drones} of "
                               f"{len(listed) if isinstance(listed, list) else 'no'} drones")
        doc = {**doc, "drones": listed[:drones]}
    return mission_from_dict(doc, str(path), _spec_position(path.read_text()))

