"""bipedbench: a multi-engine benchmark and cross-validation harness for legged locomotion."""

__version__ = "0.1.0"
