"""regrind: one-demonstration dexterous tool skills. One package per pipeline stage."""

__version__ = "0.1.0"
