"""The CasADi MPC: :mod:`.model` (prediction model and NLP, built once) and
:mod:`.controller` (parameters per step, warm-started solves, sanitised inputs, fallbacks
and the safe stop)."""

from .controller import QPSOLS, SOLVERS, MPCController
from .model import MPCModel, MPCWeights

__all__ = ["MPCController", "MPCModel", "MPCWeights", "QPSOLS", "SOLVERS"]
