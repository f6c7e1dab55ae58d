"""Contract-driven robust MPC (RAMPC, SAMPC, fixed-setting baseline); see rampc.py."""

from onboard.control.config import ControllerConfig
from onboard.control.rampc import ContractMPC, Decision

__all__ = ["ContractMPC", "ControllerConfig", "Decision"]
