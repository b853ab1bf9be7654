"""Plant models of the benchmark (pure functions of ``(t, x, u, params, d)``)."""

from plants.remus import PAPER, REMUS_3DOF, RemusParams, remus_rhs, rhs

__all__ = ["PAPER", "REMUS_3DOF", "RemusParams", "remus_rhs", "rhs"]
