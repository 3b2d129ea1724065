"""Joint reactions and driver forces from Lagrange multipliers."""

import jax
import jax.numpy as jnp
import numpy as np

from ._math import rotate
from ._model import Model
from ._solution import RESULTS, Solution
from ._system import ConstraintSystem, augment


def reaction_names(model: Model) -> tuple[str, ...]:
    """Names of the constraints (joints then drivers) in row order, each once."""
    return tuple(dict.fromkeys(model.row_names()))


def driver_names(model: Model) -> tuple[str, ...]:
    """Names of the drivers in row order."""
    return model.driver_names


def _aggregation(model: Model):
    names = model.row_names()
    unique = reaction_names(model)
    return np.asarray([[1.0 if r == u else 0.0 for r in names] for u in unique]).reshape(len(unique), len(names))


def split_reactions(model: Model, system: ConstraintSystem, lam):
    """Reaction of each constraint on its two bodies, (nconstraint, 2, 3), global frame.

    Entry [c, 0] acts on the first body of constraint c, [c, 1] on the second:
    [Fx N, Fy N, torque about the body's centre of mass N m], from -Phi_q^T lambda.
    """
    agg = jnp.asarray(_aggregation(model))[:, :, None]
    # sums over each constraint's rows as broadcast-and-reduce, which XLA fuses with their
    # neighbours (a `dot` is a kernel of its own)
    on_i = jnp.sum(agg * (-system.jac_i * lam[:, None])[None], axis=1)
    on_j = jnp.sum(agg * (-system.jac_j * lam[:, None])[None], axis=1)
    return jnp.stack([on_i, on_j], axis=1)


def reactions_in_body_frames(model: Model, q, reactions):
    """Rotate reactions (..., nconstraint, 2, 3) into the frames of the bodies they act on."""
    rows = model.constraint_rows()
    first = dict()
    for name, _, _, bi, bj, _ in rows:
        first.setdefault(name, (bi, bj))
    bodies = np.asarray([first[n] for n in reaction_names(model)], dtype=int).reshape(-1, 2)  # (nconstraint, 2)
    phi = augment(q)[..., 2] if q.ndim == 2 else jax.vmap(lambda x: augment(x)[:, 2])(q)
    angles = phi[..., bodies]  # (..., nconstraint, 2)
    force = rotate(-angles, reactions[..., :2])
    return jnp.concatenate([force, reactions[..., 2:]], axis=-1)


def driver_reactions(model: Model, q, t, lam):
    """Force or torque each driver applies along its driven coordinate, (ndriver,) N or N m:
    lambda . d Phi / d f over the driver's rows."""
    if not model.drivers:
        return jnp.zeros((0,), q.dtype)
    qa = augment(q)
    start = model.njoint_equations
    out = []
    for g in model.drivers:
        k, neq = len(g), g.nequations
        bi, bj = np.asarray(g.body_i), np.asarray(g.body_j)
        direction = g.force_direction(qa[bi], qa[bj], t).reshape(k, neq)
        out.append(jnp.sum(lam[start : start + k * neq].reshape(k, neq) * direction, axis=1))
        start += k * neq
    return jnp.concatenate(out)


def instant_outputs(model: Model, system: ConstraintSystem, q, qd, t, lam):
    """What a `Solution` reports at one instant besides the state: (reactions (nconstraint, 2, 3),
    driver reactions (ndriver,), max |Phi|, max |Phi_q qd + Phi_t|)."""
    position = jnp.max(jnp.abs(system.phi), initial=0.0)
    velocity = jnp.max(jnp.abs(jnp.sum(system.jac * qd.reshape(1, -1), axis=1) + system.phi_t), initial=0.0)
    return split_reactions(model, system, lam), driver_reactions(model, q, t, lam), position, velocity


def make_solution(model: Model, t, q, qd, qdd, lam, outputs, work, status, t_fail, fail_row):
    """Assemble a `Solution` from histories (ns, ...) and the stacked `instant_outputs`, after
    `hold_finite`: a non-finite value in any history is a failure at its sample's time."""
    reactions, drivers, position, velocity = outputs
    histories = dict(q=q, qd=qd, qdd=qdd, lam=lam, reactions=reactions, driver_reactions=drivers,
                     position_violation=position, velocity_violation=velocity, work=work)  # fmt: skip
    histories, status, t_fail, fail_row = hold_finite(t, histories, status, t_fail, fail_row)
    return Solution(
        t=t, **histories, reactions_local=reactions_in_body_frames(model, histories["q"], histories["reactions"]),
        status=status, t_fail=t_fail, fail_row=fail_row, body_names=model.body_names,
        row_names=tuple(model.row_names()), reaction_names=reaction_names(model), driver_names=driver_names(model),
    )


def hold_finite(t, histories, status, t_fail, fail_row):
    """Histories {name: (ns, ...)} with every sample from the first one holding a NaN or inf
    (in any history) replaced by the sample before it, and the status updated: `nonfinite` at
    that sample's time unless a failure is recorded at an earlier time. Returns (histories,
    status, t_fail, fail_row)."""
    ns = t.shape[0]
    finite = jnp.ones((ns,), bool)
    for value in histories.values():
        finite &= jnp.all(jnp.isfinite(value.reshape(ns, -1)), axis=1)
    first = jnp.argmax(~finite)
    bad = ~jnp.all(finite)
    earlier = bad & ((status == RESULTS.successful) | (t[first] < t_fail))
    status, t_fail, fail_row = jnp.where(earlier, RESULTS.nonfinite, status), jnp.where(earlier, t[first], t_fail), jnp.where(earlier, -1, fail_row)
    index = jnp.arange(ns)
    keep = jnp.where(bad & (index >= first), jnp.maximum(first - 1, 0), index)
    return {k: v[keep] for k, v in histories.items()}, status, t_fail, fail_row
