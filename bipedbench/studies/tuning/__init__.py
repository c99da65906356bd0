"""Gait tuning: basic motion, step map, periodic orbits, search and the tuner."""
