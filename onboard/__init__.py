"""Onboard service for the companion computer: anytime estimators, contract-driven robust
MPC, reference tracking and the MAVSDK vehicle link (to come; see DESIGN.md)."""
