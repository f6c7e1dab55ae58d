"""Offline profiling of anytime estimators: error-delay curves and contract tables from
logged data (to come; see DESIGN.md)."""
