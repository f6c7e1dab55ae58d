"""Ground station: STL specifications and robustness, the Smooth Operator solver, and
(to come) mission files, the fleet planner, plan export, publishing and monitoring."""
