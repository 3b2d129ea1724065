"""Design variables and their samplers, and the physical range of the values a design may set.

A `Design` names the free model leaves (`Variable`: a `ParameterSet` path with a range) and draws
design points (ndesign, nvar) from a sampler: a full grid, uniform random, a Latin hypercube or
an explicit table. `check_physical` refuses values outside the physical range of the leaf they
set (the engine's `jaxmbd.PHYSICAL_BOUNDS`) before anything runs.
"""

import csv
import dataclasses
import itertools

import numpy as np

from jaxmbd import (
    PHYSICAL_BOUNDS, AbstractContact, ConfigurationError, Distance, ModelError, RotationalSpringDamper, SpringDamper,
)

from ..params import PATH_PATTERN, Parameter, ParameterSet

SAMPLERS = ("grid", "random", "lhs", "table")


@dataclasses.dataclass(frozen=True)
class Variable:
    """One design variable: a model path (see `jaxmbd.fitting.params`) in [min, max].

    `n`: number of grid levels (grid sampler); `name`: CSV column, default the path; `unit`.
    """

    path: str
    min: float
    max: float
    n: int | None = None
    name: str | None = None
    unit: str = ""

    @property
    def label(self):
        return self.name or self.path


@dataclasses.dataclass(frozen=True)
class Design:
    """The design variables and their samplers; every sampler returns values (ndesign, nvar)."""

    variables: tuple

    def __post_init__(self):
        object.__setattr__(self, "variables", tuple(self.variables))
        if not self.variables:
            raise ConfigurationError("a design needs at least one variable")
        for v in self.variables:
            if not v.max >= v.min:
                raise ConfigurationError(f"design variable {v.label!r}: max {v.max} below min {v.min}")

    @property
    def names(self):
        return tuple(v.label for v in self.variables)

    def _scale(self, u):
        lo = np.array([v.min for v in self.variables], float)
        hi = np.array([v.max for v in self.variables], float)
        return lo + u * (hi - lo)

    def grid(self):
        """Full factorial grid, `Variable.n` levels each (end points included); last varies fastest."""
        for v in self.variables:
            if not v.n or v.n < 1:
                raise ConfigurationError(f"grid sampler: design variable {v.label!r} needs n >= 1 levels")
        levels = [np.linspace(v.min, v.max, v.n) for v in self.variables]
        return np.array(list(itertools.product(*levels)), float).reshape(-1, len(self.variables))

    def random(self, n, seed=0):
        """n designs uniform in the box, reproducible from `seed`."""
        return self._scale(np.random.default_rng(seed).random((int(n), len(self.variables))))

    def lhs(self, n, seed=0):
        """Latin hypercube of n designs: each variable's range cut in n equal strata, exactly one
        design in each, strata paired at random (reproducible from `seed`)."""
        rng = np.random.default_rng(seed)
        n = int(n)
        u = np.stack([(rng.permutation(n) + rng.random(n)) / n for _ in self.variables], axis=1)
        return self._scale(u)

    def table(self, file):
        """Designs read from a CSV file with one column per variable (named by its label)."""
        with open(file, newline="") as f:
            rows = list(csv.DictReader(f))
        missing = [k for k in self.names if rows and k not in rows[0]]
        if not rows or missing:
            raise ModelError(f"{file}: design table needs rows and the columns {list(self.names)} (missing {missing})")
        return np.array([[float(r[k]) for k in self.names] for r in rows], float)

    def sample(self, kind, n=None, seed=0, file=None):
        """Dispatch on `kind` in SAMPLERS."""
        if kind == "grid":
            return self.grid()
        if kind == "random":
            return self.random(n, seed)
        if kind == "lhs":
            return self.lhs(n, seed)
        if kind == "table":
            return self.table(file)
        raise ConfigurationError(f"unknown sampler {kind!r}; use one of {SAMPLERS}")

    def parameter_set(self, model):
        """`ParameterSet` with identity transforms: z = physical values in variable order."""
        return ParameterSet(model, [Parameter(v.path, unit=v.unit, name=v.label) for v in self.variables])


# The lower bound (`jaxmbd.Bound`: value, strict) of each leaf a design may set, by the engine's
# rule for its quantity (`jaxmbd.PHYSICAL_BOUNDS`, which `ModelBuilder` and the model-file reader
# apply too; springs and dampers, which the builder does not check, by their physical range:
# stiffness, damping and free length >= 0). Other leaves (points, angles, driver functions,
# preloads) are unbounded.
_BODY_QUANTITIES = {"mass": "mass", "inertia": "inertia"}
_LEAF_QUANTITIES = (
    (Distance, {"length": "length"}),
    (SpringDamper, {"k": "spring_stiffness", "c": "spring_damping", "l0": "free_length"}),
    (RotationalSpringDamper, {"k": "spring_stiffness", "c": "spring_damping"}),
    (AbstractContact, {"stiffness": "contact_stiffness", "exponent": "exponent", "smoothing": "smoothing",
                       "approach_velocity": "approach_velocity", "damping": "contact_damping", "mu": "mu",
                       "radius": "radius", "radius_i": "radius", "radius_j": "radius",
                       "tangential_stiffness": "tangential_stiffness"}),
)


def lower_bound(model, path):
    """(bound, strict) that the leaf at parameter path `path` must exceed (strict) or reach, or
    None where it is unbounded (or the path is not understood: `ParameterSet` says why)."""
    match = PATH_PATTERN.match(path)
    if match is None:
        return None
    section, name, field, _ = match.groups()
    if section == "bodies":
        return PHYSICAL_BOUNDS.get(_BODY_QUANTITIES.get(field, ""))
    if section == "forces":
        owners = [f for f in model.forces if f.name == name]
    else:
        owners = [g for g in (model.joints if section == "joints" else model.drivers) if name in g.names]
    for cls, quantities in _LEAF_QUANTITIES:
        if owners and isinstance(owners[0], cls):
            return PHYSICAL_BOUNDS.get(quantities.get(field, ""))
    return None


def check_physical(model, design: Design, values, what="design"):
    """Refuse design values (ndesign, nvar) that are not finite or lie outside the physical
    range of the leaf they set (`lower_bound`). **Raises** `ModelError` naming the variable,
    the first offending value and its index (row of `values`)."""
    values = np.asarray(values, float).reshape(-1, len(design.variables))
    for k, v in enumerate(design.variables):
        x = values[:, k]
        bound = lower_bound(model, v.path)
        bad = ~np.isfinite(x) if bound is None else ~bound.admits(x)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            rule = "finite" if bound is None else bound.rule
            raise ModelError(f"design variable {v.label!r} ({v.path}): {what} index {i} has the value "
                             f"{float(x[i])!r}, outside its physical range (must be {rule}; {int(bad.sum())} of "
                             f"{len(x)} {what}s are); narrow its min/max")
