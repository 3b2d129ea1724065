"""jaxmbd.fitting: parameter identification (installed as `jaxmbd.fitting`).

Say what is free (`Parameter`, `ParameterSet`), write residuals or a loss as pure functions of
the unconstrained vector z (see `losses`), and fit them with `least_squares`
(Levenberg-Marquardt) or `minimize` (optax Adam or L-BFGS). The `FitResult` carries fitted
values with standard errors, correlations and identifiability warnings, and writes its files.
"""

from . import losses as losses
from .optimize import least_squares as least_squares
from .optimize import minimize as minimize
from .params import Parameter as Parameter
from .params import ParameterSet as ParameterSet
from .result import FitResult as FitResult
from .uncertainty import Uncertainty as Uncertainty
from .uncertainty import uncertainty as uncertainty
