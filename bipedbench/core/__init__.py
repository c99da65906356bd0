"""The engine-free core: the walker's spec, its state and kinematics, the contact law, terrains,
configuration checking, errors and atomic file writes. Imports nothing else of bipedbench."""
