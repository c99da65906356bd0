"""The Box2D engine's tuned gaits (``<scenario>-box2d-<contact>.toml``), shipped as package data.

bipedbench finds this folder through :attr:`bipedbench_box2d.adapter.Box2dEngine.gait_package`;
``bipedbench tune --engine box2d`` and ``bipedbench control --engine box2d --write`` write here.
"""
