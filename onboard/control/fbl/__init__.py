"""Feedback-linearisation robust MPC (FBL-RMPC) for control-affine systems; see rmpc.py."""

from onboard.control.fbl.design import FblConfig, FblContract, FblDesign, design
from onboard.control.fbl.rmpc import FblDecision, FblMemory, FblRmpc

__all__ = ["FblConfig", "FblContract", "FblDecision", "FblDesign", "FblMemory", "FblRmpc", "design"]
