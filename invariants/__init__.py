"""Tensor invariants of polynomial vector fields by undetermined coefficients, exactly."""
