"""bipedbench-box2d: the Box2D engine for bipedbench, registered as a plugin.

The adapter lives in :mod:`bipedbench_box2d.adapter` and is found by bipedbench through the
``bipedbench.engines`` entry point ``box2d`` (it is imported only when the engine is selected).
Its tuned gaits ship as package data in ``bipedbench_box2d/gaits/``.
"""

__version__ = "0.1.0"
