"""auv-bench: a comparative control benchmark for trajectory tracking of underactuated AUVs."""

__version__ = "0.1.0"
__all__ = ["__version__"]
