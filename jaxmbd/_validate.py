"""The physical range of each model quantity: one rule per quantity, used by `ModelBuilder`, the
model-file reader (`jaxmbd.io`), the pre-run check of a built model (`_checks.check_model_values`)
and, through the public `jaxmbd.PHYSICAL_BOUNDS`, the design sweeps and the OpenSim reader."""

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ._errors import ModelError


class Bound(NamedTuple):
    """A lower bound: a value must be finite and exceed `lower` (`strict`) or reach it."""

    lower: float
    strict: bool

    def admits(self, value: npt.ArrayLike) -> np.ndarray:
        """Whether each of `value` (scalar or array) is finite and within the bound (NaN is not)."""
        x = np.asarray(value, dtype=float)
        inside = (x > self.lower) if self.strict else (x >= self.lower)
        return np.isfinite(x) & inside

    @property
    def rule(self) -> str:
        """"> 0", ">= 0", ...: the bound as a comparison."""
        return f"{'>' if self.strict else '>='} {self.lower:g}"

    def violation(self, value: float) -> str | None:
        """None if `value` (scalar) is admitted, else "must be positive, got -1.0" (or similar)."""
        if bool(self.admits(value)):
            return None
        if np.isinf(value):
            return f"must be finite, got {value}"
        if self.lower == 0:
            return f"must be {'positive' if self.strict else 'non-negative'}, got {value}"
        return f"must be {self.rule}, got {value}"


_POSITIVE, _NONNEGATIVE = Bound(0.0, True), Bound(0.0, False)

#: Quantity -> `Bound`. Bodies: `mass` kg, `inertia` kg m^2 about the centre of mass. Distance
#: constraints: `length` m. Springs and dampers (point-to-point and rotational; the builder does not
#: check them, a sweep does): `spring_stiffness` N/m or N m/rad, `spring_damping` N s/m or
#: N m s/rad, `free_length` m. Contacts: `contact_stiffness` N/m^n, `exponent` n, `smoothing` m/s,
#: `approach_velocity` m/s, `contact_damping` (chi s/m or a restitution; the builder also keeps a
#: restitution in (0, 1]), friction `mu`, bristle `tangential_stiffness` N/m, `radius` m.
PHYSICAL_BOUNDS = {
    "mass": _POSITIVE,
    "inertia": _POSITIVE,
    "length": _POSITIVE,
    "spring_stiffness": _NONNEGATIVE,
    "spring_damping": _NONNEGATIVE,
    "free_length": _NONNEGATIVE,
    "contact_stiffness": _POSITIVE,
    "exponent": _POSITIVE,
    "smoothing": _POSITIVE,
    "approach_velocity": _POSITIVE,
    "contact_damping": _NONNEGATIVE,
    "mu": _NONNEGATIVE,
    "tangential_stiffness": _POSITIVE,
    "radius": _NONNEGATIVE,
}


def check_quantity(quantity: str, value, where: str, label: str | None = None) -> float:
    """`value` as a float if `PHYSICAL_BOUNDS[quantity]` admits it; else `ModelError`
    "{where}: {label} must be positive, got {value}" (`label` defaults to `quantity`)."""
    problem = PHYSICAL_BOUNDS[quantity].violation(value)
    if problem is not None:
        raise ModelError(f"{where}: {label or quantity} {problem}")
    return float(value)


def check_mass(value, where: str) -> float:
    """A body's mass (kg, > 0) as a float; `ModelError` naming `where` otherwise."""
    return check_quantity("mass", value, where)


def check_inertia(value, where: str) -> float:
    """A body's moment of inertia about its centre of mass (kg m^2, > 0); `ModelError` otherwise."""
    return check_quantity("inertia", value, where)


def check_length(value, where: str) -> float:
    """A distance constraint's length (m, > 0); `ModelError` otherwise."""
    return check_quantity("length", value, where)
