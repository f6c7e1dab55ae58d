"""How accurate a flight's estimates really were, per estimator setting, beside its contract.

The onboard log's plan rows carry the estimate the controller used (``p_est``, carried to the
tick, ENU m) and the setting it was computed at (``est_setting``); the vehicle's true
position at the tick comes from its state CSV (UNIX s, ENU m). Per setting, the flight's ε is
what the contract table states for it: the ∞-norm over axes of the 90th percentile of
|estimate − truth| (:func:`profiling.metrics.epsilon_m`, anchored). One flight's ε strays from
the table's, which pools several profiling flights: the table also gives the ε of its least accurate
flight (``error_m_worst_dataset``). A setting's contract is kept in a flight when its flown ε
is within that (within ε itself where the table has no such figure); a setting with fewer
than :data:`MIN_ESTIMATES` estimates in the flight is not judged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from profiling.metrics import epsilon_m
from wire.contracts import SettingContract

MIN_ESTIMATES = 20
"""Fewer estimates at a setting than this (a second of flight) make no percentile to judge."""


@dataclass(frozen=True)
class SettingAccuracy:
    """One setting's estimates in one flight: how many, their ε (m), and the table's ε and
    worst-flight ε for the setting (m; None where the table has no such setting or figure)."""

    estimates: int
    epsilon_m: float
    contract_m: float | None
    contract_worst_m: float | None

    @property
    def kept(self) -> bool | None:
        """The flown ε within the contract's stray (None: no contract, or too few estimates)."""
        if self.contract_m is None or self.estimates < MIN_ESTIMATES:
            return None
        return self.epsilon_m <= (self.contract_worst_m if self.contract_worst_m is not None else self.contract_m)

    def to_json(self) -> dict:
        return {"estimates": self.estimates, "epsilon_m": self.epsilon_m, "contract_m": self.contract_m,
                "contract_worst_m": self.contract_worst_m, "kept": self.kept}


def estimate_accuracy(rows: list[dict], truth: np.ndarray,
                      contracts: dict[str, SettingContract]) -> dict[str, SettingAccuracy]:
    """Per setting, the accuracy of the estimates used in ``rows`` (plan rows of an onboard
    log) against ``truth`` ((N, ≥ 4): UNIX s, then x, y, z in ENU m, time-ordered), beside
    the flight's contract table (``contracts`` by setting name), in the table's order (settings
    it lacks last). Rows without an estimate or its setting (refused, missing, the autopilot's
    position) count for none."""
    errors: dict[str, list[np.ndarray]] = {}
    for row in rows:
        setting, p_est = row.get("est_setting"), row.get("p_est")
        if setting is None or p_est is None:
            continue
        true_p = np.array([np.interp(row["t"], truth[:, 0], truth[:, k]) for k in (1, 2, 3)])
        errors.setdefault(setting, []).append(np.asarray(p_est, float) - true_p)
    accuracy = {}
    order = {name: i for i, name in enumerate(contracts)}
    for setting, e in sorted(errors.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0])):
        c = contracts.get(setting)
        accuracy[setting] = SettingAccuracy(len(e), epsilon_m(np.array(e)),
                                            None if c is None else c.error_m,
                                            None if c is None else c.error_m_worst_dataset)
    return accuracy
