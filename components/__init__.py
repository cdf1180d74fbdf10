"""CDPR co-simulation components: pure physics and the three FMI 2.0 slave classes."""

__version__ = "0.1.0"
