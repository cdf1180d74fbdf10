"""CDPR co-simulation components: pure physics, the five slave classes (FMI 2.0 and FMI 3.0
FMUs) and their build."""

__version__ = "0.1.0"
