"""Plant models of the benchmark: pure kernels around named parameter sets (see :mod:`bench.plants.base`)."""

from bench.plants.base import Plant
from bench.plants.remus import PAPER, REMUS_3DOF, RemusParams, remus_kernel, remus_rhs, rhs

__all__ = ["PAPER", "REMUS_3DOF", "Plant", "RemusParams", "remus_kernel", "remus_rhs", "rhs"]
