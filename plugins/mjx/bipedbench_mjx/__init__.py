"""MuJoCo MJX (JAX) engine for bipedbench: the MuJoCo adapter's model, stepped by MJX in float64.

Importing the package (and the adapter, which the registry loads) imports no JAX: the first
model built or law made does, through :mod:`bipedbench_mjx.jaxsetup`.
"""
