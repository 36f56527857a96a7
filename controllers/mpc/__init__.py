"""The CasADi MPC: :mod:`.model` (prediction model and NLP, built once),
:mod:`.stagewise` (the same NLP stage by stage, for fatrop), :mod:`.solvers` (ipopt /
fatrop / sqpmethod construction, which linear solvers load), :mod:`.compiled` (the NLP's
functions compiled to C, cached per machine) and
:mod:`.controller` (parameters per step, warm-started solves, sanitised inputs, fallbacks
and the safe stop)."""

from .controller import MPCController
from .model import MPCModel, MPCWeights
from .solvers import LINEAR_SOLVERS, QPSOLS, SOLVERS

__all__ = ["LINEAR_SOLVERS", "MPCController", "MPCModel", "MPCWeights", "QPSOLS", "SOLVERS"]
