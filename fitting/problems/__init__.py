"""jaxmbd.fitting.problems: the identification problems of the fitting toolkit, one module each."""

from . import device as device
from . import residual as residual
