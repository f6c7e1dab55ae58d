"""Simulated sensors: the rendered downward camera and rangefinder, and a EuRoC recorder."""
