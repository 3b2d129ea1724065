"""Host-side structural checks run before tracing an analysis."""

import jax
import numpy as np

from ._errors import ModelError
from ._model import Model
from ._system import constraint_system, prepare

# Relative singular-value level below which a constraint row counts as redundant.
RANK_TOL = 1e-9


@jax.jit
def _jacobian(model, q, t):
    return constraint_system(prepare(model), q, jax.numpy.zeros_like(q), t).jac


def _concrete(tree) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def check_constraint_rank(model: Model, q, t: float, analysis: str):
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
