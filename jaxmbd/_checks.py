"""Host-side checks run before tracing an analysis: model values, time grids, options, and the
rank of the constraints."""

import math
import numbers
import os

import jax
import jax.core
import numpy as np

from ._compile import jit
from ._contact import AbstractContact
from ._custom_types import ArrayLike, Float
from ._errors import ModelError
from ._model import Model
from ._validate import PHYSICAL_BOUNDS, check_quantity
from ._system import constraint_system

# Relative singular-value level below which a constraint row counts as redundant.
RANK_TOL = 1e-9


@jit
def _jacobian(model, q, t):
    return constraint_system(model.prepared(), q, jax.numpy.zeros_like(q), t).jac


def _concrete(tree) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def check_constraint_rank(model: Model, q: Float[ArrayLike, "nbody 3"], t: float, analysis: str) -> None:
    """Raise `ModelError` naming the redundant constraints if Phi_q at (q, t) lacks full row rank.

    Skipped when the model or q are traced (inside a user's jit/vmap/grad)."""
    if model.nconstraints == 0 or not _concrete((model, q)):
        return
    jac = np.asarray(_jacobian(model, q, t))
    scale = max(np.abs(jac).max(), 1e-300)
    names = model.row_names()
    kept, redundant = [], []
    for row in range(jac.shape[0]):
        trial = jac[kept + [row]] / scale
        if np.linalg.svd(trial, compute_uv=False)[-1] > RANK_TOL:
            kept.append(row)
        else:
            redundant.append(names[row])
    if redundant:
        listed = ", ".join(repr(n) for n in dict.fromkeys(redundant))
        raise ModelError(
            f"{analysis}: the constraint Jacobian at t = {t:g} s has rank {len(kept)} for {jac.shape[0]} "
            f"equations; equations of {listed} repeat what earlier constraints already impose "
            "(remove them, or check the initial configuration for a singular posture)"
        )


def check_fully_driven(model: Model, analysis: str) -> None:
    """Raise `ModelError` unless the model has zero degrees of freedom (as many independent
    constraint equations as coordinates), as a kinematic analysis needs. A structure check: it
    runs on traced models too."""
    if model.ndof != 0:
        raise ModelError(
            f"{analysis} needs a kinematically driven system with zero degrees of freedom; this model has "
            f"{3 * model.nbody} coordinates and {model.nconstraints} constraint equations "
            f"({model.ndof} degrees of freedom): "
            + ("add drivers" if model.ndof > 0 else "remove redundant constraints")
        )


# Share of the machine's memory that a run's saved histories may take before it is refused.
HISTORY_MEMORY_FRACTION = 0.5


def check_model_values(model: Model, analysis: str):
    """Raise `ModelError` naming the field of the first non-finite model value, a non-positive
    mass or inertia, a bristle contact's non-positive `tangential_stiffness`, or a negative
    Baumgarte parameter. Skipped when the model is traced."""
    if not _concrete(model):
        return
    for path, leaf in jax.tree_util.tree_flatten_with_path(model)[0]:
        value = np.asarray(leaf)
        if np.issubdtype(value.dtype, np.inexact) and not np.all(np.isfinite(value)):
            raise ModelError(f"{analysis}: model field {jax.tree_util.keystr(path)} holds a non-finite value ({value.tolist()})")
    for field in ("mass", "inertia"):
        value = np.asarray(getattr(model, field))
        bad = np.flatnonzero(~PHYSICAL_BOUNDS[field].admits(value))
        if bad.size:
            i = int(bad[0])
            check_quantity(field, value[i], f"{analysis}: body {model.body_names[i]!r}")
    for force in model.forces:
        if isinstance(force, AbstractContact) and force.has_deflection:
            value = np.ravel(np.asarray(force.tangential_stiffness))
            bad = np.flatnonzero(~PHYSICAL_BOUNDS["tangential_stiffness"].admits(value))
            if bad.size:
                check_quantity("tangential_stiffness", value[bad[0]], f"{analysis}: contact {force.name!r}")
    for field in ("alpha", "beta"):
        value = float(np.asarray(getattr(model, field)))
        if value < 0:
            raise ModelError(f"{analysis}: Baumgarte {field} must be >= 0 (1/s), got {value}: a negative value destabilises the constraints")


def check_time_grid(t0: float, t1: float, dt: float, analysis: str, *, save_every: int = 1, allow_empty: bool = False) -> int:
    """The number of steps of the grid t0, t0 + dt, ..., t1 (s, Python floats); `ValueError`
    naming the argument unless all are finite, dt > 0, t1 > t0 (or t1 == t0 with
    `allow_empty`), (t1 - t0)/dt whole and divisible by `save_every`."""
    for name, value in (("t0", t0), ("t1", t1), ("dt", dt)):
        if not math.isfinite(value):
            raise ValueError(f"{analysis}: {name} must be a finite number of seconds, got {value}")
    if not dt > 0:
        raise ValueError(f"{analysis}: dt must be positive, got dt={dt}")
    if not (t1 > t0 or (allow_empty and t1 == t0)):
        raise ValueError(f"{analysis}: need t1 {'>=' if allow_empty else '>'} t0, got t0={t0}, t1={t1}")
    nsteps = (t1 - t0) / dt
    if not math.isfinite(nsteps) or abs(nsteps - round(nsteps)) > 1e-6 * max(1.0, nsteps):
        raise ValueError(f"{analysis}: (t1 - t0) / dt must be a whole number of steps, got {nsteps} (t0={t0}, t1={t1}, dt={dt})")
    nsteps = int(round(nsteps))
    if not (isinstance(save_every, int) and save_every >= 1) or nsteps % save_every:
        raise ValueError(f"{analysis}: save_every={save_every} must be a positive integer dividing the number of steps {nsteps}")
    return nsteps


def check_history_size(model: Model, nsamples: int, analysis: str, state_size: int = 0):
    """Refuse, with the figure, a run whose saved histories (states, accelerations, multipliers,
    reactions, twice for intermediates) would not fit in half the memory."""
    ncon = len(dict.fromkeys(model.row_names()))
    floats_per_sample = 2 * (9 * model.nbody + model.nconstraints + 12 * ncon + len(model.driver_names) + 4 + state_size)
    need = 8.0 * nsamples * floats_per_sample
    limit = HISTORY_MEMORY_FRACTION * _memory_bytes()
    if need > limit:
        raise ValueError(
            f"{analysis}: {nsamples:.4g} saved samples of {floats_per_sample} values need about {_bytes(need)}, more than "
            f"half of this machine's {_bytes(_memory_bytes())}; save fewer samples (save_every, a larger dt or a shorter run)"
        )


def check_positive(analysis: str, **values):
    """`ValueError` naming the first option that is not a finite positive number."""
    for name, value in values.items():
        if not (isinstance(value, numbers.Real) and math.isfinite(value) and float(value) > 0):
            raise ValueError(f"{analysis}: {name} must be a finite positive number, got {value!r}")


def _memory_bytes() -> float:
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 16e9


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000:
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"
