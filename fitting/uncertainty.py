"""Standard errors, correlations and identifiability from the residual Jacobian at an optimum.

With residuals r (n,) and their Jacobian J (n, p) with respect to the physical parameters, the
Gauss-Newton covariance is s^2 (J^T J)^+, s^2 = |r|^2 / (n - p). Which combinations the data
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
    order = np.argsort(-np.abs(direction))
    terms = [f"{direction[i]:+.2f} {names[i]}" for i in order[:limit] if abs(direction[i]) >= 0.1]
    return " ".join(terms)


def uncertainty(
    jacobian: npt.ArrayLike, residuals: npt.ArrayLike, values: npt.ArrayLike, names: Sequence[str],
    data_rows: int | None = None, scales: npt.ArrayLike | None = None,
) -> Uncertainty:
    """`Uncertainty` of a least-squares fit.

    **Arguments:** `jacobian` (n, p) d residuals / d physical values at the optimum,
    `residuals` (n,), `values` (p,) the fitted physical values, `names` (p,); `data_rows`: the
    first rows that are data (the rest priors); `scales` (p,): typical magnitudes of the
    parameters for the relative sensitivities (default |value|, 1 where a value is 0). Standard errors use every row (the priors'
    information included); identifiability uses the data rows only, since a prior makes any
    combination look determined.
    """
    jac = np.asarray(jacobian, float)
    r = np.asarray(residuals, float)
    values = np.asarray(values, float)
    n, p = jac.shape
    dof = max(n - p, 1)
    s2 = float(r @ r) / dof
    if not np.all(np.isfinite(jac)):
        nan = np.full((p, p), np.nan)
        return Uncertainty(np.full(p, np.nan), nan, nan, np.full(p, np.nan), nan, ("the residual Jacobian is not finite: no standard errors",))
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > s[0] * 1e-12 if s.size and s[0] > 0 else np.zeros_like(s, bool)
    inverse = (vt[keep].T / s[keep] ** 2) @ vt[keep]
    cov = s2 * inverse
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    # a parameter taking part in a null direction of the whole Jacobian is not determined at all
    null = np.abs(vt[~keep]).max(axis=0) > 0.1 if (~keep).any() else np.zeros(p, bool)
    stderr = np.where(null, np.inf, stderr)
    scale = np.where(stderr > 0, stderr, 1.0)
    corr = cov / np.outer(scale, scale)
    np.fill_diagonal(corr, 1.0)

    data = jac if data_rows is None else jac[:data_rows]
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
