"""Identified vehicle models: how the autopilot's translational loop answers a setpoint.

Written by ``logicflight identify`` (:mod:`profiling.identify`) and loaded by the onboard
controller (``OnboardConfig.model``), so the schema lives here, below both. JSON::

    {"schema": "logicflight.vehicle_model", "version": 1,
     "source": "sitl emulator, 2 flights", "control_period_s": 0.05,
     "w_quantile": 0.999,                 # the quantile W is taken at
     "axes": {"x": {"dead_time_s": 0.03, "lag_s": 0.11, "drag_per_s": 0.25,
                    "bias_mps2": 0.05,    # a steady acceleration (wind), reported; W covers it
                    "w_mps2": 0.07,       # W: that quantile of |one-step residual|
                    "residual_max_mps2": 0.09, "residual_rms_mps2": 0.02,
                    "r2": 0.998, "samples": 1200},
              "y": {...}, "z": {...}}}

Per ENU axis: v̇ = a − c v, ȧ = (u − a)/τ, u delayed by θ (``onboard.control.model``);
the one-step residual is (v_measured(k+1) − v_predicted(k+1)) / h with the prediction from
the measured velocity at k, in m/s²: what the controller's disturbance set W must cover.
Units: seconds, 1/s, m/s².
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, model_validator

from wire.validation import read_json_model

SCHEMA = "logicflight.vehicle_model"
VERSION = 1
AXIS_NAMES = ("x", "y", "z")


class VehicleModelError(ValueError):
    """A vehicle model that cannot be used; the message names the file and the field."""


class AxisFit(BaseModel):
    """One axis's identified response and the residuals it leaves."""

    model_config = ConfigDict(extra="forbid")

    dead_time_s: float = Field(ge=0, le=1)
    lag_s: float = Field(ge=0, le=5)
    drag_per_s: float = Field(ge=0, le=10)
    bias_mps2: float = Field(0.0, ge=-50, le=50, description="steady acceleration (wind through the drag); inside W")
    w_mps2: float = Field(ge=0, le=50, description="W: the stated quantile of |one-step residual|")
    w_compensated_mps2: float | None = Field(None, ge=0, le=50, description="W of a controller whose law "
                                             "cancels the bias (fbl-rmpc): the stated quantile of "
                                             "|one-step residual − bias|")
    residual_max_mps2: float = Field(ge=0)
    residual_rms_mps2: float = Field(ge=0)
    r2: float = Field(le=1)
    samples: int = Field(ge=0)

    @model_validator(mode="after")
    def _finite(self) -> "AxisFit":
        for name, value in self.model_dump().items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{name} must be finite")
        return self


class VehicleModel(BaseModel):
    """A versioned vehicle model (see the module docstring for the layout)."""

    model_config = ConfigDict(extra="forbid")

    schema_: str = Field(default=SCHEMA, alias="schema")
    version: int = VERSION
    source: str = ""
    control_period_s: float = Field(gt=0)
    w_quantile: float = Field(gt=0, le=1)
    axes: dict[str, AxisFit]

    @model_validator(mode="after")
    def _check(self) -> "VehicleModel":
        if self.schema_ != SCHEMA:
            raise ValueError(f"schema must be {SCHEMA!r}, got {self.schema_!r}")
        if self.version != VERSION:
            raise ValueError(f"version {self.version} is not supported (this build reads {VERSION})")
        if sorted(self.axes) != sorted(AXIS_NAMES):
            raise ValueError(f"axes must be exactly {list(AXIS_NAMES)}, got {sorted(self.axes)}")
        lags = [self.axes[a].lag_s > 0 for a in AXIS_NAMES]
        if any(lags) and not all(lags):
            raise ValueError("lag_s must be positive on every axis or zero on every axis")
        return self

    def per_axis(self, field: str) -> tuple[float, float, float]:
        """(x, y, z) values of one AxisFit field."""
        return tuple(float(getattr(self.axes[a], field)) for a in AXIS_NAMES)  # type: ignore[return-value]

    def dump(self) -> dict:
        return self.model_dump(by_alias=True, mode="json")

    def write(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.dump(), indent=2) + "\n")


def read_vehicle_model(path: str | Path) -> VehicleModel:
    """Load and validate a vehicle model; errors name the file and the field."""
    return read_json_model(path, VehicleModel, VehicleModelError, "vehicle model")
