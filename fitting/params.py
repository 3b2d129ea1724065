"""Free parameters of a model: which leaves are fitted, by dotted path, with transforms and priors.

A `ParameterSet` maps one flat unconstrained vector z (what optimisers see) to physical values
and a `Model` with those values in place; every other leaf keeps its value, so nothing is copied
by hand. Paths name leaves the way users think of them:

- `bodies.<body>.mass` (kg), `bodies.<body>.inertia` (kg m^2, about the centre of mass),
  `bodies.<body>.com` (2,) m: a shift of the body's centre of mass in its own frame; every
  body-fixed point of that body (joints, drivers, spring attachments) and `q0` move with it, so
  the geometry of the mechanism and its initial motion stay the same (points of applied
  loads are not moved);
- `forces.<force>.<field>` (e.g. `forces.knee_spring.k`), `joints.<joint>.<field>` and
  `drivers.<driver>.<field>` (e.g. `joints.knee.points_j`), `drivers.<driver>.function.<field>`;
- a trailing `[i]` picks one component: `joints.knee.points_j[1]`.
"""

import copy
import dataclasses
import math
import re
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from jaxmbd import ConfigurationError, Model, ModelError
from jaxmbd.geometry import perpendicular, rotate

TRANSFORMS = ("identity", "log", "softplus", "box")


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One free parameter (scalar or small array) of a model.

    **Arguments:**
    - `path`: where it lives in the model (see the module docstring).
    - `transform`: "identity", "log" or "softplus" (positive quantities), or ("box", lo, hi).
    - `initial`: physical start value; default the model's current value.
    - `unit`: for tables and reports ("kg", "N m/rad", ...).
    - `prior`: (mean, sd) in physical units, pulled toward with `ParameterSet.prior_residuals`.
    - `name`: display name, default the path.
    - `setter`: `(model, value) -> model` for parametrisations a path cannot express; `path` is
      then only a label.
    """

    path: str
    transform: str | tuple = "identity"
    initial: float | tuple | None = None
    unit: str = ""
    prior: tuple[float, float] | None = None
    name: str | None = None
    setter: Callable | None = None

    @property
    def label(self) -> str:
        return self.name or self.path


# transforms -------------------------------------------------------------------------------------
def _kind(transform):
    kind = transform[0] if isinstance(transform, tuple) else transform
    if kind not in TRANSFORMS:
        raise ConfigurationError(f"unknown transform {transform!r}; use one of {TRANSFORMS} (box as ('box', lo, hi))")
    return kind


def to_physical(transform, z):
    kind = _kind(transform)
    if kind == "log":
        return jnp.exp(z)
    if kind == "softplus":
        return jax.nn.softplus(z)
    if kind == "box":
        lo, hi = transform[1], transform[2]
        return lo + (hi - lo) * jax.nn.sigmoid(z)
    return z


def physical_slope(transform, z) -> np.ndarray:
    """d to_physical(transform, z) / dz, elementwise, in NumPy (no tracing or compiling)."""
    kind, z = _kind(transform), np.asarray(z, float)
    sigmoid = lambda u: np.exp(-np.logaddexp(0.0, -u))  # 1 / (1 + exp(-u)), to full precision in both tails
    if kind == "log":
        return np.exp(z)
    if kind == "softplus":
        return sigmoid(z)
    if kind == "box":
        return (float(transform[2]) - float(transform[1])) * sigmoid(z) * sigmoid(-z)
    return np.ones_like(z)


def transform_bounds(transform) -> tuple[float, float]:
    """(lo, hi): the physical values that `transform` reaches only as z goes to -inf or +inf."""
    kind = _kind(transform)
    if kind in ("log", "softplus"):
        return 0.0, math.inf
    if kind == "box":
        return float(transform[1]), float(transform[2])
    return -math.inf, math.inf


def to_unconstrained(transform, value, label):
    kind = _kind(transform)
    value = np.asarray(value, dtype=float)
    if kind in ("log", "softplus") and np.any(value <= 0):
        raise ModelError(f"parameter {label!r}: transform {kind!r} needs a positive start value, got {value}")
    if kind == "log":
        return np.log(value)
    if kind == "softplus":
        return value + np.log(-np.expm1(-value))
    if kind == "box":
        lo, hi = transform[1], transform[2]
        if not (lo < hi) or np.any(value <= lo) or np.any(value >= hi):
            raise ModelError(f"parameter {label!r}: start value {value} not inside its box ({lo}, {hi})")
        u = (value - lo) / (hi - lo)
        return np.log(u) - np.log1p(-u)
    return value


# paths --------------------------------------------------------------------------------------------
#: A parameter path: (section, name, field, index or None) as match groups.
PATH_PATTERN = re.compile(r"^(bodies|forces|joints|drivers)\.([^.\[\]]+)\.([A-Za-z_][\w.]*)(?:\[(\d+)\])?$")


@dataclasses.dataclass(frozen=True)
class _Leaf:
    """Where a path points: `where(model)` gives the array, `row` the entry in it (or None)."""

    where: Callable | None
    row: int | None
    component: int | None


def _find(groups, name, what, model_names):
    for gi, g in enumerate(groups):
        if name in g.names:
            return gi, list(g.names).index(name)
    raise ModelError(f"no {what} named {name!r}; {what}s are {model_names}")


def _resolve(model: Model, path: str) -> _Leaf:
    match = PATH_PATTERN.match(path)
    if match is None:
        raise ModelError(
            f"parameter path {path!r} not understood; use bodies.<body>.mass|inertia|com, "
            "forces.<force>.<field>, joints.<joint>.<field>, drivers.<driver>.<field> (optionally [i])"
        )
    section, name, field, component = match.groups()
    component = None if component is None else int(component)
    if section == "bodies":
        if name not in model.body_names:
            raise ModelError(f"parameter {path!r}: no body named {name!r}; bodies are {list(model.body_names)}")
        row = model.body_names.index(name)
        if field in ("mass", "inertia"):
            return _Leaf(lambda m: getattr(m, field), row, component)
        if field == "com":
            return _Leaf(None, row, component)
        raise ModelError(f"parameter {path!r}: bodies have mass, inertia and com")
    if section == "forces":
        names = [f.name for f in model.forces]
        if name not in names:
            raise ModelError(f"parameter {path!r}: no force named {name!r}; forces are {names}")
        index = names.index(name)
        where = _attribute_path(lambda m: m.forces[index], field, path)
        return _Leaf(where, None, component)
    groups = model.joints if section == "joints" else model.drivers
    every = [n for g in groups for n in g.names]
    gi, row = _find(groups, name, section[:-1], every)
    where = _attribute_path((lambda m: m.joints[gi]) if section == "joints" else (lambda m: m.drivers[gi]), field, path)
    return _Leaf(where, row, component)


def _attribute_path(base, field, path):
    parts = field.split(".")

    def where(m):
        node = base(m)
        for p in parts:
            node = getattr(node, p)
        return node

    return where


def _check_array(model, leaf, path):
    try:
        value = leaf.where(model)
    except AttributeError:
        raise ModelError(f"parameter {path!r}: no such field") from None
    if not isinstance(value, jax.Array) or not jnp.issubdtype(value.dtype, jnp.floating):
        raise ModelError(f"parameter {path!r} is not an array of numbers")
    return value


def _shift_com(model: Model, row: int, shift):
    """Move body `row`'s centre of mass by `shift` (2,) m in its frame, keeping its geometry."""
    body = row + 1  # augmented numbering: ground is 0

    def moved(entry):
        changes = {}
        for side in entry.point_sides:
            bodies, points = getattr(entry, f"body_{side}"), f"points_{side}"
            if isinstance(bodies, int):
                if bodies == body:
                    changes[points] = getattr(entry, points) - shift
            else:
                mask = np.asarray(bodies) == body
                if mask.any():
                    changes[points] = getattr(entry, points) - jnp.asarray(mask, float)[:, None] * jnp.asarray(shift)[None, :]
        if not changes:
            return entry
        return eqx.tree_at(lambda e: [getattr(e, k) for k in changes], entry, list(changes.values()))

    arm = rotate(model.q0[row, 2], shift)
    q0 = model.q0.at[row, :2].add(arm)
    qd0 = model.qd0.at[row, :2].add(model.qd0[row, 2] * perpendicular(arm))
    return model.replace(
        joints=tuple(moved(g) for g in model.joints),
        drivers=tuple(moved(g) for g in model.drivers),
        forces=tuple(moved(f) for f in model.forces),
        q0=q0,
        qd0=qd0,
    )


# the set ----------------------------------------------------------------------------------------
class ParameterSet:
    """The free parameters of `model` and the map z -> (values, model).

    **Arguments:**
    - `model`: the base model; everything not named stays as it is.
    - `parameters`: a sequence of `Parameter`.
    - `total_mass`: if given (kg), `apply` rescales the free body masses so that the model's
      total mass equals it (the weighed subject), the others held.
    - `prior_weight`: multiplies the prior residuals (as sqrt) in `prior_residuals`.

    **Raises:** `ModelError` naming the parameter whose path, transform or start value is wrong.
    """

    def __init__(self, model: Model, parameters: Sequence[Parameter], *, total_mass: float | None = None, prior_weight: float = 1.0):
        self.model = model
        self.parameters = tuple(parameters)
        if not self.parameters:
            raise ModelError("no free parameters given")
        labels = [p.label for p in self.parameters]
        duplicates = sorted({n for n in labels if labels.count(n) > 1})
        if duplicates:
            raise ModelError(f"parameters given twice: {duplicates}")
        self.total_mass = total_mass
        self.prior_weight = float(prior_weight)
        self._leaves, z0, self._sizes, self._shapes = [], [], [], []
        for p in self.parameters:
            leaf = None if p.setter is not None else _resolve(model, p.path)
            current = self._current(model, p, leaf)
            start = current if p.initial is None else np.broadcast_to(np.asarray(p.initial, float), current.shape)
            z0.append(to_unconstrained(p.transform, start, p.label).reshape(-1))
            self._leaves.append(leaf)
            self._sizes.append(int(np.size(current)))
            self._shapes.append(np.shape(current))
        self.z0 = jnp.asarray(np.concatenate(z0))
        if total_mass is not None:
            self._mass_rows = [leaf.row for p, leaf in zip(self.parameters, self._leaves) if leaf is not None and p.path.endswith(".mass")]
            if not self._mass_rows:
                raise ModelError("total_mass given but no body mass is free")
        self.names = tuple(
            p.label if size == 1 else f"{p.label}[{i}]"
            for p, size in zip(self.parameters, self._sizes)
            for i in range(size)
        )
        self.units = tuple(p.unit for p, size in zip(self.parameters, self._sizes) for _ in range(size))

    @staticmethod
    def _current(model, p, leaf):
        if leaf is None:
            if p.initial is None:
                raise ModelError(f"parameter {p.label!r} has a setter: give its initial value")
            return np.asarray(p.initial, dtype=float)
        if leaf.where is None:  # com shift, relative to the model's current centre of mass
            value = np.zeros(2)
        else:
            value = np.asarray(_check_array(model, leaf, p.path))
            if leaf.row is not None:
                value = value[leaf.row]
        return value if leaf.component is None else np.asarray(value[leaf.component])

    def __len__(self):
        return len(self.names)

    def split(self, z: jax.Array) -> list[jax.Array]:
        """Physical values, one array per `Parameter`, from z (p,)."""
        out, start = [], 0
        for p, size, shape in zip(self.parameters, self._sizes, self._shapes):
            out.append(to_physical(p.transform, z[start : start + size]).reshape(shape))
            start += size
        return out

    def slopes(self, z: npt.ArrayLike) -> np.ndarray:
        """d value / dz of every scalar (p,) at z (the transforms are elementwise; `physical_slope`)."""
        z, out, start = np.asarray(z, float), [], 0
        for p, size in zip(self.parameters, self._sizes):
            out.append(physical_slope(p.transform, z[start : start + size]))
            start += size
        return np.concatenate(out)

    def values(self, z: jax.Array) -> dict[str, jax.Array]:
        """{scalar name: physical value} for z (p,)."""
        flat = jnp.concatenate([jnp.reshape(v, -1) for v in self.split(z)])
        return dict(zip(self.names, flat))

    def apply(self, model: Model | None, z: jax.Array) -> Model:
        """`model` (default the base model) with the free parameters at z; jit- and grad-safe."""
        model = self.model if model is None else model
        for p, leaf, value in zip(self.parameters, self._leaves, self.split(z)):
            model = self._set(model, p, leaf, value)
        if self.total_mass is not None:
            rows = jnp.asarray(self._mass_rows)
            free = jnp.sum(model.mass[rows])
            held = jnp.sum(model.mass) - free
            model = model.replace(mass=model.mass.at[rows].multiply((self.total_mass - held) / free))
        return model

    def put(self, model: Model, index: int, value: jax.Array) -> Model:
        """`model` with parameter number `index` (of `parameters`) at the physical `value`."""
        return self._set(model, self.parameters[index], self._leaves[index], value)

    @staticmethod
    def _set(model, p, leaf, value) -> Model:
        if leaf is None:
            return p.setter(model, value)
        if leaf.where is None:
            shift = value if leaf.component is None else jnp.zeros(2).at[leaf.component].set(value)
            return _shift_com(model, leaf.row, shift)
        array = leaf.where(model)
        index = tuple(i for i in (leaf.row, leaf.component) if i is not None)
        new = array.at[index].set(value) if index else jnp.broadcast_to(value, array.shape).astype(array.dtype)
        return eqx.tree_at(leaf.where, model, new)

    @property
    def nprior(self) -> int:
        """How many rows `prior_residuals` has: the scalars with a prior."""
        return sum(int(np.size(v)) for p, v in zip(self.parameters, self.split(jnp.asarray(self.z0))) if p.prior is not None)

    def prior_residuals(self, z: jax.Array) -> jax.Array:
        """(value - mean) / sd * sqrt(prior_weight) for every scalar with a prior, (nprior,)."""
        terms = []
        for p, value in zip(self.parameters, self.split(z)):
            if p.prior is not None:
                mean, sd = p.prior
                terms.append(jnp.reshape((value - mean) / sd, -1))
        if not terms:
            return jnp.zeros(0)
        return math.sqrt(self.prior_weight) * jnp.concatenate(terms)

    def scales(self, z: npt.ArrayLike) -> np.ndarray:
        """Typical magnitude of each scalar (p,): max(|value|, prior sd), 1 where both are 0;
        the unit of a "relative change" in identifiability reports."""
        out = []
        for p, value in zip(self.parameters, self.split(jnp.asarray(z))):
            v = np.abs(np.asarray(value, float)).reshape(-1)
            sd = 0.0 if p.prior is None else abs(float(p.prior[1]))
            out.append(np.maximum(v, sd))
        scales = np.concatenate(out)
        return np.where(scales > 0, scales, 1.0)

    def structure(self) -> tuple | None:
        """What `apply` and `prior_residuals` depend on besides `constants()`, hashable: the
        parameters' labels, paths, transform kinds, setters and shapes, which have priors, the
        total mass, the prior weight, and the base model's tree structure with its arrays'
        shapes and dtypes. Sets of equal structure can share one compiled program that takes
        `constants()` as an argument (see `with_constants`); None if the model holds an
        unhashable non-array leaf."""
        specs = tuple((p.label, p.path, _kind(p.transform), p.setter, p.prior is not None, shape)
                      for p, shape in zip(self.parameters, self._shapes))  # fmt: skip
        leaves, treedef = jax.tree.flatten(self.model)
        described = []
        for leaf in leaves:
            if isinstance(leaf, (jax.Array, np.ndarray)):
                described.append((np.shape(leaf), np.dtype(leaf.dtype).str))
            else:
                try:
                    hash(leaf)
                except TypeError:
                    return None
                described.append(("static", leaf))
        return specs, self.total_mass, self.prior_weight, treedef, tuple(described)

    def constants(self) -> dict:
        """The numbers `apply` and `prior_residuals` use besides z, as a pytree of arrays:
        `model` (the base model's arrays, None elsewhere), `boxes` ((lo, hi) of each box
        transform, None for the others) and `priors` ((mean, sd) or None), one entry per
        parameter."""
        boxes = [(jnp.asarray(p.transform[1], float), jnp.asarray(p.transform[2], float)) if _kind(p.transform) == "box" else None
                 for p in self.parameters]  # fmt: skip
        priors = [None if p.prior is None else (jnp.asarray(p.prior[0], float), jnp.asarray(p.prior[1], float)) for p in self.parameters]
        return {"model": eqx.filter(self.model, eqx.is_array), "boxes": boxes, "priors": priors}

    def with_constants(self, constants: dict) -> "ParameterSet":
        """This set with the base model's arrays, boxes and priors of `constants` (as
        `constants()` gives them; inside a trace, tracers): one compiled function of (z,
        constants) then serves every set of the same `structure()`, e.g. the fits of one
        problem to other data."""
        out = copy.copy(self)
        out.model = eqx.combine(constants["model"], eqx.filter(self.model, eqx.is_array, inverse=True))
        out.parameters = tuple(
            dataclasses.replace(p, transform=p.transform if box is None else ("box", *box), prior=None if prior is None else tuple(prior))
            for p, box, prior in zip(self.parameters, constants["boxes"], constants["priors"])
        )
        return out

    def initial_values(self) -> dict:
        """{scalar name: physical start value} as floats."""
        return {k: float(v) for k, v in self.values(self.z0).items()}


def concatenated(*sets: ParameterSet) -> ParameterSet:
    """One `ParameterSet` over the tuple of the sets' models: its z is the sets' z vectors end
    to end, `apply(None, z)` the tuple of models each with its
    set's parameters, and the priors those of every set. For fits of several models to several
    signals with one parameter vector. Labels must differ between the sets; sets with a
    `total_mass` or a `prior_weight` other than 1 are refused (their rescaling would be lost).

    **Raises:** `ModelError` naming the set or label at fault."""
    parameters = []
    for i, s in enumerate(sets):
        if s.total_mass is not None or s.prior_weight != 1.0:
            raise ModelError(f"parameter set {i}: total_mass and prior_weight cannot be concatenated")
        for j, (p, value) in enumerate(zip(s.parameters, s.split(s.z0))):
            parameters.append(dataclasses.replace(p, initial=tuple(np.reshape(np.asarray(value), -1)) if np.ndim(value) else float(value),
                                                  name=p.label, setter=_routed(s, i, j)))  # fmt: skip
    return ParameterSet(tuple(s.model for s in sets), parameters)  # pyright: ignore[reportArgumentType]


def _routed(s: ParameterSet, i: int, j: int) -> Callable:
    def setter(models, value):
        return (*models[:i], s.put(models[i], j, value), *models[i + 1 :])

    return setter
