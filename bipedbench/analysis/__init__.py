"""Periodic-orbit analysis: the Poincaré section and step map of a walk, the shooting solvers
and Floquet multipliers."""
