"""Offline profiling of anytime estimators: dataset readers, error metrics, error-delay
curves and the contract tables the controller loads (``logicflight profile``)."""
