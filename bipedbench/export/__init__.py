"""Exporters of the biped spec to model formats other tools load (MJCF, URDF)."""
