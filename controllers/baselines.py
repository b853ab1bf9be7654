"""The two sliding-mode baselines of the paper: Ashrafiuon et al. (eq 7) and its
correction (eq 9), each under the paper's dynamic layer (eqs 16-24).

References
----------
Paper: "Trajectory Tracking Sliding Mode Control of Underactuated AUVs",
section 4.1 (eqs 7, 8, 9), section 5 (gains). Ashrafiuon et al. [6] (eq 7) and
the correction proposed in [26] (eq 9). ``docs/equations.md``
section 3 states the three kinematic layers, section 4 the shared dynamic layer.

The three SMC variants differ only in the earth-frame velocity ``w = (p, q)``
they ask for (docs/equations.md section 3):

=====================  ===================  ===================
law                    ``p``                ``q``
=====================  ===================  ===================
eq (7), Ashrafiuon     ``x_d'``             ``y_d'``
eq (9), corrected      ``x_d' - k x_e``     ``y_d' - k y_e``
=====================  ===================  ===================

Both reuse :func:`bench.controllers.smc.smc_law` (its linear kinematic layer,
``saturated = 0``, with ``k = 0`` for eq (7)); no part of the law is copied
here. Each has its own frozen gains dataclass holding exactly the gains its
law uses, so the logged configuration shows nothing the law ignores.
"""

from __future__ import annotations

from dataclasses import dataclass

from bench.control import Information, Tunable, validate_gains
from bench.registry import controllers
from bench.controllers.smc import SlidingModeController, SMCGains

__all__ = ["AshrafiuonGains", "AshrafiuonSMC", "CorrectedGains", "CorrectedSMC", "DynamicLayerGains"]


# The defaults are read from SMCGains, the one place holding the paper's values
# (section 5): the dynamic layer is the same law with the same gains.
@dataclass(frozen=True)
class DynamicLayerGains:
    """Gains of the dynamic layer (16)-(24) alone; defaults are the paper's, section 5."""

    lambda_1: float = SMCGains.lambda_1  #: surge surface, eq (16) (1/s)
    lambda_2: float = SMCGains.lambda_2  #: sway surface integral gain, eq (17) (1/s^2)
    lambda_3: float = SMCGains.lambda_3  #: sway surface, eq (17) (1/s)
    k_1: float = SMCGains.k_1  #: proportional reaching gain, eq (20) (1/s)
    k_2: float = SMCGains.k_2  #: proportional reaching gain, eq (21) (1/s)
    W_1: float = SMCGains.W_1  #: switching gain, eq (20) (m/s^2)
    W_2: float = SMCGains.W_2  #: switching gain, eq (21) (m/s^3)
    gamma: float = SMCGains.gamma  #: slope of tanh(gamma s) replacing sign(s) (not given by the paper)
    b_min: float = SMCGains.b_min  #: |b| below this is singular (m/(s kg m^2))

    def __post_init__(self) -> None:
        validate_gains(self)


@dataclass(frozen=True)
class AshrafiuonGains(DynamicLayerGains):
    """Gains of eq (7) with the dynamic layer (16)-(24); defaults are the paper's, section 5.

    Eq (7) has no position feedback, hence no position gain: these are the
    dynamic layer's gains and nothing else.
    """


@dataclass(frozen=True)
class CorrectedGains(DynamicLayerGains):
    """Gains of eq (9) with the dynamic layer (16)-(24).

    The paper gives no ``k`` for eq (9); the default ``k = 0.5`` (1/s) equals
    the paper's ``k_x = k_y`` of eq (10), so the two laws have the same
    position gain near the reference (where ``tanh`` is linear).
    """

    k: float = SMCGains.k_x  #: position gain of eq (9) (1/s); = k_x, the paper gives none


#: ``bench tune``'s ranges of the dynamic layer (16)-(24), the paper SMC's (:attr:`bench.controllers.smc.PaperSMC.tunable`:
#: each holds the paper's value and the REMUS scale's, datasets/gains/smc-*-remus.toml); b_min is not tuned.
DYNAMIC_LAYER_TUNABLE = {
    "lambda_1": Tunable(0.03, 20.0),  # 1/s: paper 2, REMUS 0.3
    "lambda_2": Tunable(0.05, 50.0),  # 1/s^2: paper 7, REMUS 0.5
    "lambda_3": Tunable(0.1, 50.0),  # 1/s: paper 8, REMUS 1.4
    "k_1": Tunable(0.0, 5.0, log=False),  # 1/s: linear, the paper's 0 included (REMUS 0.5)
    "k_2": Tunable(0.0, 5.0, log=False),  # 1/s: linear, the paper's 0 included (REMUS 1.0)
    "W_1": Tunable(0.005, 5.0),  # m/s^2: paper 0.5, REMUS 0.05
    "W_2": Tunable(0.01, 30.0),  # m/s^3: paper 3, REMUS 0.1
    "gamma": Tunable(0.5, 100.0),  # boundary-layer slope: paper 10, REMUS 5
}


class _LinearLayerSMC(SlidingModeController):
    """The dynamic layer (16)-(24) under the linear kinematic layer of eq (9)."""

    saturated = False

    def position_gain(self) -> float:
        """``k`` of eq (9) (1/s); 0 gives eq (7)."""
        raise NotImplementedError

    def kinematic_args(self) -> tuple[float, float, float, float, float]:
        """``saturated = 0`` (linear layer, ``k = k_x``); ``k_y``, ``l_x``, ``l_y`` are unused by it."""
        k = self.position_gain()
        return (0.0, k, k, 1.0, 1.0)


@controllers.register("smc-ashrafiuon")
class AshrafiuonSMC(_LinearLayerSMC):
    """Ashrafiuon et al. [6]: desired velocities of eq (7), no position feedback; dynamic layer eqs (16)-(24).

    ``u_d = x_d' cos psi + y_d' sin psi``, ``v_d = -x_d' sin psi + y_d' cos psi``:
    the constants ``C_1, C_2`` of eq (8) never enter, so an initial offset is
    never corrected (case II), and from rest on the circle ``u_d(0) = 0`` makes
    ``b = 0`` in eq (23) at ``t = 0`` (docs/equations.md section 4): the run ends
    ``singular``.
    """

    name = "smc-ashrafiuon"
    description = "Ashrafiuon et al.'s SMC: desired velocities eq (7) (no position feedback), control (16)-(24)"
    equations = "eqs (7), (16)-(24)"
    information = Information(model="nominal", velocity="ground", current="unknown", preview=0.0)
    Gains = AshrafiuonGains
    tunable = dict(DYNAMIC_LAYER_TUNABLE)  # eq (7) has no position gain: the dynamic layer only

    def position_gain(self) -> float:
        return 0.0


@controllers.register("smc-corrected")
class CorrectedSMC(_LinearLayerSMC):
    """The correction of [26]: desired velocities of eq (9); dynamic layer eqs (16)-(24).

    ``p = x_d' - k x_e``, ``q = y_d' - k y_e``: linear, unsaturated position
    feedback. ``k = 0.5`` (1/s) unless configured: the paper gives no value for
    eq (9); 0.5 is its ``k_x = k_y`` of eq (10).
    """

    name = "smc-corrected"
    description = "Corrected SMC of [26]: desired velocities eq (9) (k = 0.5 unless set), control (16)-(24)"
    equations = "eqs (9), (16)-(24)"
    information = Information(model="nominal", velocity="ground", current="unknown", preview=0.0)
    Gains = CorrectedGains
    #: eq (9)'s k (1/s): paper-scale 0.5, REMUS 0.125; above 5 it outruns a 20 Hz loop
    tunable = {"k": Tunable(0.02, 5.0), **DYNAMIC_LAYER_TUNABLE}

    def position_gain(self) -> float:
        return self.gains.k
