"""Inverse dynamics: multipliers, joint reactions and driver forces from a known motion."""

import jax
import jax.numpy as jnp

from ._compile import jit
from ._custom_types import Array, Float
from ._linalg import solve_spd
from ._model import Model
from ._reactions import driver_reactions, split_reactions
from ._square import solve_square
from ._system import constraint_system, generalized_forces


def multipliers(model: Model, q, qd, qdd, t, system=None):
    """lambda (m,) from Phi_q^T lambda = Q - M qdd at one instant; least squares when the model
    has degrees of freedom left (Phi_q (m, n) with m < n: the motion need not be consistent)."""
    system = constraint_system(model, q, qd, t) if system is None else system
    rhs = generalized_forces(model, q, qd, t).reshape(-1) - model.mass_diagonal() * qdd.reshape(-1)
    jt = system.jac.T
    if jt.shape[0] == jt.shape[1]:
        return solve_square(jt, rhs)
    # full row rank (redundant constraints are rejected before tracing): normal equations
    return solve_spd(system.jac @ jt, system.jac @ rhs)[0]


@jit
def inverse_dynamics(
    model: Model, t: Float[Array, " ns"], q: Float[Array, "ns nbody 3"], qd: Float[Array, "ns nbody 3"], qdd: Float[Array, "ns nbody 3"]
) -> dict[str, Array]:
    """Reactions along a motion t (ns,), q, qd, qdd (ns, nbody, 3) of a driven model.

    **Returns:** dict with `lam` (ns, m), `reactions` (ns, nconstraint, 2, 3) global frame
    (see `Solution`), `driver_reactions` (ns, ndriver) N or N m, and `residual` (ns,): the
    largest |Phi_q^T lambda - (Q - M qdd)|, zero when the motion is consistent with the model.
    """
    model = model.prepared()

    def at(ti, qi, qdi, qddi):
        sys = constraint_system(model, qi, qdi, ti)
        lam = multipliers(model, qi, qdi, qddi, ti, sys)
        rhs = generalized_forces(model, qi, qdi, ti).reshape(-1) - model.mass_diagonal() * qddi.reshape(-1)
        residual = jnp.max(jnp.abs(sys.jac.T @ lam - rhs))
        return lam, split_reactions(model, sys, lam), driver_reactions(model, qi, ti, lam), residual

    lam, reac, drv, residual = jax.vmap(at)(jnp.asarray(t), q, qd, qdd)
    return {"lam": lam, "reactions": reac, "driver_reactions": drv, "residual": residual}
