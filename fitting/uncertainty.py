"""Standard errors, correlations and identifiability from the residual Jacobian at an optimum.

With residuals r (n,) and their Jacobian J (n, p) with respect to the physical parameters, the
Gauss-Newton covariance is s^2 (J^T J)^+, s^2 = |r|^2 / (n - p). Rows of several signals (knee
angles in deg and forces in body weights, say) are weighted by choices of units, not by their
noise, so one pooled s^2 would make the errors depend on those choices: given `groups`, each
group g of rows has its own variance s_g^2 = |r_g|^2 / (n_g - p_g), p_g the leverage of its rows
(the trace of the hat matrix J (J^T J)^+ J^T over them: p over all groups, a block's own
parameter count when J is block diagonal), and the covariance is the sandwich
(J^T J)^+ J^T diag(s_g^2) J (J^T J)^+ of the estimate the fit made. With one group that is
s^2 (J^T J)^+; for independent blocks it is each block's fit alone. Which combinations the data
cannot tell apart shows in the singular values of the *relative* sensitivity matrix
J diag(|value|) (each column: the change of the residuals for a 100 % change of one parameter),
normalised by the largest: a small one names a direction in parameter space along which the fit
barely changes, e.g. shank mass up and centre-of-mass distance down in proportion.
Host-side NumPy: the matrices are small and this runs once per fit.
"""

import dataclasses
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

# Singular values of the relative sensitivity matrix below this fraction of the largest, and
# correlations beyond this magnitude, are reported.
WEAK_DIRECTION = 1e-3
STRONG_CORRELATION = 0.95


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """`stderr` (p,) and `covariance` (p, p) in physical units, `correlation` (p, p),
    `singular_values` (p,) of the relative sensitivity matrix (largest first, normalised to 1),
    `directions` (p, p) its right singular vectors as columns, and `warnings`: one sentence per
    weakly determined combination or strongly correlated pair."""

    stderr: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    singular_values: np.ndarray
    directions: np.ndarray
    warnings: tuple[str, ...]


def _combination(direction, names, limit=4):
    """The largest terms of a direction (p,), signed so that its largest one is positive (a
    singular vector's sign is arbitrary, and rounding can flip it)."""
    order = np.argsort(-np.abs(direction))
    direction = direction * np.sign(direction[order[0]]) if direction.size and direction[order[0]] else direction
    terms = [f"{direction[i]:+.2f} {names[i]}" for i in order[:limit] if abs(direction[i]) >= 0.1]
    return " ".join(terms)


def check_groups(groups: Sequence[npt.ArrayLike], n: int) -> None:
    """**Raises** `ValueError` unless `groups` (row indices) take each of the n rows once."""
    rows = np.concatenate([np.asarray(g, int).reshape(-1) for g in groups]) if groups else np.zeros(0, int)
    if rows.size and (rows.min() < 0 or rows.max() >= n) or np.any(np.bincount(rows, minlength=n) != 1):
        raise ValueError(f"groups must take each of the {n} residual rows once")


def _row_variances(r, u_kept, p, groups) -> np.ndarray:
    """Each row's residual variance (n,): |r|^2 / (n - p) without `groups`, else its group's
    |r_g|^2 / (n_g - p_g), p_g the leverage (hat-matrix diagonal, from the kept left singular
    vectors u_kept (n, k)) of the group's rows."""
    n = r.shape[0]
    if groups is None:
        return np.full(n, float(r @ r) / max(n - p, 1))
    check_groups(groups, n)
    leverage = np.sum(u_kept**2, axis=1)
    out = np.empty(n)
    for rows in groups:
        rows = np.asarray(rows, int)
        dof = max(rows.size - float(np.sum(leverage[rows])), 1.0)
        out[rows] = float(r[rows] @ r[rows]) / dof
    return out


def uncertainty(
    jacobian: npt.ArrayLike, residuals: npt.ArrayLike, values: npt.ArrayLike, names: Sequence[str],
    data_rows: int | None = None, scales: npt.ArrayLike | None = None, groups: Sequence[npt.ArrayLike] | None = None,
) -> Uncertainty:
    """`Uncertainty` of a least-squares fit.

    **Arguments:** `jacobian` (n, p) d residuals / d physical values at the optimum,
    `residuals` (n,), `values` (p,) the fitted physical values, `names` (p,); `data_rows`: the
    first rows that are data (the rest priors); `scales` (p,): typical magnitudes of the
    parameters for the relative sensitivities (default |value|, 1 where a value is 0); `groups`:
    row indices of each signal with its own noise level, a partition of the rows (default: one
    group). Standard errors use every row (the priors'
    information included); identifiability uses the data rows only, since a prior makes any
    combination look determined, each divided by its group's s_g so that signals count by their
    residual scale, not their unit.
    """
    jac = np.asarray(jacobian, float)
    r = np.asarray(residuals, float)
    values = np.asarray(values, float)
    n, p = jac.shape
    if not np.all(np.isfinite(jac)):
        nan = np.full((p, p), np.nan)
        return Uncertainty(np.full(p, np.nan), nan, nan, np.full(p, np.nan), nan, ("the residual Jacobian is not finite: no standard errors",))
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > s[0] * 1e-12 if s.size and s[0] > 0 else np.zeros_like(s, bool)
    inverse = (vt[keep].T / s[keep] ** 2) @ vt[keep]
    row_variance = _row_variances(r, u[:, keep], p, groups)
    cov = inverse @ (jac.T * row_variance[None, :]) @ jac @ inverse
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # a parameter taking part in a null direction of the whole Jacobian is not determined at all
    null = np.abs(vt[~keep]).max(axis=0) > 0.1 if (~keep).any() else np.zeros(p, bool)
    stderr = np.where(null, np.inf, stderr)
    scale = np.where(stderr > 0, stderr, 1.0)
    corr = cov / np.outer(scale, scale)
    np.fill_diagonal(corr, 1.0)

    noise = np.sqrt(row_variance)
    whitened = jac / np.where(noise > 0, noise, 1.0)[:, None]
    data = whitened if data_rows is None else whitened[:data_rows]
    scales = np.where(values != 0, np.abs(values), 1.0) if scales is None else np.asarray(scales, float)
    scales = np.where(np.isfinite(scales) & (scales > 0), scales, 1.0)  # a value driven to infinity: no scale of its own
    relative = data * scales
    _, rs, rvt = np.linalg.svd(relative, full_matrices=False)
    top = rs[0] if rs.size and rs[0] > 0 else 1.0
    rs = rs / top
    warnings = [f"{names[int(i)]} went to {values[i]}: the data do not bound it (its term has no effect at the optimum)"
                for i in np.nonzero(~np.isfinite(values))[0]]  # fmt: skip
    for k in np.nonzero(rs < WEAK_DIRECTION)[0]:
        warnings.append(
            f"weakly determined combination (relative singular value {rs[k]:.1e}): relative changes "
            f"{_combination(rvt[k], names)} leave the fit almost unchanged; the data identify only "
            "the orthogonal combinations"
        )
    for i in range(p):
        for j in range(i + 1, p):
            if abs(corr[i, j]) > STRONG_CORRELATION:
                warnings.append(
                    f"{names[i]} and {names[j]} are correlated at r = {corr[i, j]:+.3f}: the data "
                    "determine mainly a combination of the two"
                )
    return Uncertainty(stderr, cov, corr, rs, rvt.T, tuple(warnings))
