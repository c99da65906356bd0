"""Engine adapters (one module each), the adapter contract and the registry."""
