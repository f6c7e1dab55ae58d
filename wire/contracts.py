"""Contract tables: what each setting of an anytime estimator costs and how wrong it is.

Written by ``logicflight profile`` (profiling) and loaded by the onboard controller, so the
schema lives here, below both. A table is JSON::

    {"schema": "logicflight.contracts", "version": 1,
     "estimator": "vo", "dataset": "tum-fr1-rpy", "control_period_s": 0.05,
     "error_frame": "anchored",          # how ε was measured (see below; absent: "aligned")
     "settings": [                       # ordered from cheapest to most accurate
        {"setting": "100", "knobs": {"max_features": 100},
         "delay_s": 0.0041,              # the delay the controller budgets (p99 if profiled)
         "delay_s_p50": 0.0030, "delay_s_p90": 0.0038, "delay_s_p99": 0.0041,
         "error_m": 0.021,               # ε: ∞-norm over axes of the p90 |position error|
         "error_m_worst_dataset": 0.029, # optional: the ε of the profile's least accurate dataset
         "sigma_m": [0.011, 0.009, 0.013],   # per-axis standard deviation of the error
         "ate_m": 0.015, "rpe_m": 0.004,     # optional: absolute / relative trajectory error
         "cpu_s_per_frame": 0.0040,      # energy proxy: CPU time per frame
         "power_w": null,                # measured power if known (published tables)
         "frames": 200, "valid_rate": 1.0,
         "admissible": true}]}           # delay_s < control period

``error_frame``: ``anchored`` — each replay started at the truth's first pose and its errors
taken as they are, drift included, as the controller meets them; ``aligned`` — after a rigid
(or, monocular, similarity) alignment of each replay to the truth, which takes a built-up
offset out. Units: seconds, metres, watts. ``cost`` (π in the controller's α π(δ)) is the power in W
where known, else the CPU share ``cpu_s_per_frame / control_period_s`` times the power of a
busy core.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from wire.validation import read_json_model

SCHEMA = "logicflight.contracts"
VERSION = 1


class ContractError(ValueError):
    """A contract table that cannot be used; the message names the file and the field."""


class SettingContract(BaseModel):
    """One estimator setting's measured contract (units in the field names)."""

    model_config = ConfigDict(extra="forbid")

    setting: str
    knobs: dict = Field(default_factory=dict)
    delay_s: float = Field(gt=0)
    delay_s_p50: float | None = Field(default=None, ge=0)
    delay_s_p90: float | None = Field(default=None, ge=0)
    delay_s_p99: float | None = Field(default=None, ge=0)
    error_m: float = Field(gt=0)
    error_m_worst_dataset: float | None = Field(default=None, gt=0)  # how far one flight's ε strays
    sigma_m: list[float] = Field(min_length=3, max_length=3)
    ate_m: float | None = Field(default=None, ge=0)
    rpe_m: float | None = Field(default=None, ge=0)
    cpu_s_per_frame: float = Field(ge=0)
    power_w: float | None = Field(default=None, gt=0)
    frames: int = Field(default=0, ge=0)
    valid_rate: float = Field(default=1.0, ge=0, le=1)
    admissible: bool = True

    @field_validator("sigma_m")
    @classmethod
    def _positive_sigma(cls, value: list[float]) -> list[float]:
        if any(not math.isfinite(s) or s <= 0 for s in value):
            raise ValueError("expected three positive finite standard deviations (m)")
        return value

    def cost(self, control_period_s: float, core_power_w: float = 1.0) -> float:
        """π of this setting, W: its power if known, else the CPU share of a period times the
        power of one busy core (``core_power_w``; 1: the CPU share itself)."""
        if self.power_w is not None:
            return self.power_w
        return self.cpu_s_per_frame / control_period_s * core_power_w


class ContractTable(BaseModel):
    """A versioned contract table (see the module docstring for the layout)."""

    model_config = ConfigDict(extra="forbid")

    schema_: str = Field(default=SCHEMA, alias="schema")
    version: int = VERSION
    estimator: str
    dataset: str = ""
    control_period_s: float = Field(gt=0)
    error_frame: Literal["anchored", "aligned"] = "aligned"
    settings: list[SettingContract] = Field(min_length=1)

    @model_validator(mode="after")
    def _check(self) -> "ContractTable":
        if self.schema_ != SCHEMA:
            raise ValueError(f"schema must be {SCHEMA!r}, got {self.schema_!r}")
        if self.version != VERSION:
            raise ValueError(f"version {self.version} is not supported (this build reads {VERSION})")
        names = [s.setting for s in self.settings]
        if len(set(names)) != len(names):
            raise ValueError(f"setting names must be unique, got {names}")
        return self

    def admissible(self) -> list[SettingContract]:
        """The settings usable at the table's control period, cheapest first."""
        return [s for s in self.settings if s.admissible and s.delay_s < self.control_period_s]

    def dump(self) -> dict:
        return self.model_dump(by_alias=True, mode="json")

    def write(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.dump(), indent=2) + "\n")


def read_contracts(path: str | Path) -> ContractTable:
    """Load and validate a contract table; errors name the file and the field."""
    return read_json_model(path, ContractTable, ContractError, "contract table")


def published_svo_table(control_period_s: float = 0.05) -> ContractTable:
    """The published SVO profile (Odroid-U3, max corners 50/100/150/200; method.md §4).

    Only δ (p90 delay), ε and the power were published; σ per axis is taken as ε / 1.645
    (ε is the 90th percentile of |error|, so a Gaussian error would have that σ), and the
    CPU time per frame as δ (the estimator computes for its whole delay).
    """
    rows = [("50", 0.024, 0.054, 0.778), ("100", 0.030, 0.049, 0.862),
            ("150", 0.034, 0.041, 0.870), ("200", 0.038, 0.035, 0.951)]
    settings = [SettingContract(setting=name, knobs={"max_corners": int(name)}, delay_s=d,
                                delay_s_p90=d, error_m=e, sigma_m=[e / 1.645] * 3,
                                cpu_s_per_frame=d, power_w=p, admissible=d < control_period_s)
                for name, d, e, p in rows]
    return ContractTable(estimator="svo", dataset="published (Pant 2019, ch. 6)",
                         control_period_s=control_period_s, settings=settings)
