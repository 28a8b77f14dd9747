"""Steppers: Kahan, Lie-Poisson splittings, P2 splitting and the methods to compare with."""
