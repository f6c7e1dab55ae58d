"""Onboard service for the companion computer: anytime estimators (``estimation``), the
contract-driven robust MPC (``control``), the plan's reference (``reference``); the MAVSDK
vehicle link and the service itself are still to come (see DESIGN.md)."""
