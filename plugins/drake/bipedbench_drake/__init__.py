"""bipedbench-drake: the Drake (pydrake) engine for bipedbench, registered as a plugin.

The adapter lives in :mod:`bipedbench_drake.adapter` and is found by bipedbench through the
``bipedbench.engines`` entry point ``drake`` (it is imported only when the engine is selected).
"""

__version__ = "0.1.0"
