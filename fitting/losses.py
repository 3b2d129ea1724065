"""Residual terms as small pure functions: each returns a flat (n,) vector whose sum of squares
is the term's contribution, already weighted and masked, so that terms concatenate into one
least-squares problem (`combine`) or sum into a scalar loss (`sum_of_squares`).

>>> import jax.numpy as jnp
>>> tracking(jnp.array([1.0, 2.0]), jnp.array([1.0, 1.5]), scale=0.5)
Array([0., 1.], dtype=float64)
"""

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxmbd.geometry import rotate

#: A residual term: a flat vector (n,), already weighted, masked and scaled.
Residuals = Float[Array, " n"]
#: A mask over the leading axes of a term (bool or 0/1), or None for all samples.
Mask = Bool[ArrayLike, "..."] | Float[ArrayLike, "..."] | None


def tracking(
    predicted: Float[ArrayLike, "..."], measured: Float[ArrayLike, "..."], *, weight: float = 1.0, mask: Mask = None, scale: float | Float[ArrayLike, "..."] = 1.0
) -> Residuals:
    """sqrt(weight) * (predicted - measured) / scale where `mask` (same leading shape, bool or
    0/1) is set, flattened. `scale` makes terms of different units comparable (e.g. 1 deg for
    angles in rad, 1 % of body weight for forces)."""
    r = (jnp.asarray(predicted) - jnp.asarray(measured)) / scale
    if mask is not None:
        m = jnp.asarray(mask, dtype=r.dtype)
        r = r * m.reshape(m.shape + (1,) * (r.ndim - m.ndim))
    return jnp.sqrt(weight) * r.reshape(-1)


def angle_tracking(
    predicted_rad: Float[ArrayLike, "..."], measured_rad: Float[ArrayLike, "..."], *, weight: float = 1.0, mask: Mask = None, scale_deg: float = 1.0
) -> Residuals:
    """Joint-angle tracking (knee, hip, ankle) in units of `scale_deg` degrees."""
    return tracking(predicted_rad, measured_rad, weight=weight, mask=mask, scale=np.deg2rad(scale_deg))


def grf_tracking(
    predicted_n: Float[ArrayLike, "ns k"],
    measured_n: Float[ArrayLike, "ns k"],
    body_weight_n: float,
    *,
    weight: float = 1.0,
    mask: Mask = None,
    percent: float = 1.0,
) -> Residuals:
    """Ground-reaction-force tracking (ns, k) N, in units of `percent` % of body weight."""
    return tracking(predicted_n, measured_n, weight=weight, mask=mask, scale=0.01 * percent * body_weight_n)


def marker_positions(q: Float[Array, "ns nbody 3"], bodies: Sequence[int], points: Float[ArrayLike, "nmarker 2"]) -> Float[Array, "ns nmarker 2"]:
    """Global positions (ns, nmarker, 2) m of body-fixed points `points` (nmarker, 2) m (from the
    centre of mass, body frame) on body rows `bodies` (nmarker,) of q (ns, nbody, 3)."""
    qb = q[:, jnp.asarray(bodies)]
    return qb[..., :2] + rotate(qb[..., 2], jnp.asarray(points))


def marker_tracking(
    q: Float[Array, "ns nbody 3"],
    bodies: Sequence[int],
    points: Float[ArrayLike, "nmarker 2"],
    measured_m: Float[ArrayLike, "ns nmarker 2"],
    *,
    weight: float = 1.0,
    mask: Mask = None,
    scale_m: float = 0.01,
) -> Residuals:
    """Marker tracking: model markers against measured (ns, nmarker, 2) m, in units of
    `scale_m` (default 1 cm); NaN (missing) measured markers are left out."""
    predicted = marker_positions(q, bodies, points)
    measured = jnp.asarray(measured_m)
    present = jnp.isfinite(measured)
    r = jnp.where(present, predicted - jnp.where(present, measured, 0.0), 0.0)
    return tracking(r, jnp.zeros_like(r), weight=weight, mask=mask, scale=scale_m)


def driver_reaction_residuals(
    solution_like: Float[ArrayLike, "ns ndriver"],
    drivers: Sequence[str],
    driver_names: Sequence[str],
    *,
    weight: float = 1.0,
    mask: Mask = None,
    scale: float | Float[ArrayLike, "..."] = 1.0,
) -> Residuals:
    """Residual loads: the reactions (ns, ndriver) N or N m of the named drivers (e.g. pelvis
    tx, ty and tilt: the residual forces and moment an inverse-dynamics analysis needs), as an
    equation-error residual that vanishes for a perfect model and data."""
    columns = [list(driver_names).index(d) for d in drivers]
    reactions = jnp.asarray(solution_like)[:, jnp.asarray(columns)]
    return tracking(reactions, jnp.zeros_like(reactions), weight=weight, mask=mask, scale=scale)


def phase_mask(time: Float[ArrayLike, " ns"], start: float, stop: float) -> np.ndarray:
    """Boolean (ns,) mask of start <= time <= stop (a swing or a stance window), s."""
    time = np.asarray(time)
    return (time >= start) & (time <= stop)


def combine(*terms: Float[ArrayLike, "..."]) -> Residuals:
    """One residual vector from several terms."""
    return jnp.concatenate([jnp.reshape(t, -1) for t in terms])


def sum_of_squares(*terms: Float[ArrayLike, "..."]) -> Float[Array, ""]:
    """0.5 * sum of squares of all terms: the scalar loss of the same problem."""
    return 0.5 * jnp.sum(combine(*terms) ** 2)
