"""The CasADi MPC: :mod:`.model` (prediction model and NLP, built once),
:mod:`.solvers` (ipopt / sqpmethod construction, which linear solvers load) and
:mod:`.controller` (parameters per step, warm-started solves, sanitised inputs, fallbacks
and the safe stop)."""

from .controller import QPSOLS, SOLVERS, MPCController
from .model import MPCModel, MPCWeights
from .solvers import LINEAR_SOLVERS

__all__ = ["LINEAR_SOLVERS", "MPCController", "MPCModel", "MPCWeights", "QPSOLS", "SOLVERS"]
