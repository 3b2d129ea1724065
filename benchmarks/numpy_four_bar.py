"""Vectorised NumPy baseline: kinematic analysis of a batch of four-bar linkages.

The zoo four-bar (`jaxmbd.models.four_bar()`: crank 0.1 m, coupler 0.35 m, rocker 0.3 m,
1 kg rods, crank driven at theta = 0.5 + 2 pi t) with the rocker's ground pivot moved to
(x, y) per design. All B designs advance together through the samples t_k = k dt: positions
by Newton-Raphson from the predictor q + dt qd + dt^2/2 qdd (the previous sample's solution),
one more Newton correction and the velocities Phi_q qd = -Phi_t (one solve with two
right-hand sides), accelerations Phi_q qdd = gamma, multipliers
Phi_q^T lambda = Q - M qdd, each one `np.linalg.solve` on stacked (B, 9, 9) arrays. Returns
the motor torque (B, ns) N m. No JAX dependency.

Coordinates per design: q (3, 3) rows crank, coupler, rocker, columns [x m, y m, phi rad].
Rows of Phi: revolute O2 (ground-crank), A (crank-coupler), B (coupler-rocker), O4
(ground-rocker), 2 each, then the motor phi_crank - theta(t).
"""

import numpy as np

LENGTHS = (0.1, 0.35, 0.3)  # crank, coupler, rocker (m)
MASSES = (1.0, 1.0, 1.0)  # kg
THETA0, OMEGA = 0.5, 2 * np.pi  # rad, rad/s
GRAVITY = -9.81  # m/s^2 along y


def _joints(pivot):
    """Revolute joints as (body_i, body_j, s_i (B, 2), s_j (B, 2)); body -1 is the ground,
    whose point is global."""
    a, b, c = LENGTHS
    batch = pivot.shape[0]

    def const(x, y):
        return np.broadcast_to(np.array([x, y]), (batch, 2))

    return (
        (-1, 0, const(0.0, 0.0), const(-a / 2, 0.0)),
        (0, 1, const(a / 2, 0.0), const(-b / 2, 0.0)),
        (1, 2, const(b / 2, 0.0), const(c / 2, 0.0)),
        (-1, 2, pivot, const(-c / 2, 0.0)),
    )


def _point(q, qd, body, s):
    """Global position (B, 2), A' s (B, 2) and A s phid^2 (B, 2) of point s (B, 2) of a body."""
    if body < 0:
        zero = np.zeros_like(s)
        return s, zero, zero
    phi, w = q[:, body, 2], qd[:, body, 2]
    c, sn = np.cos(phi), np.sin(phi)
    arm = np.stack([c * s[:, 0] - sn * s[:, 1], sn * s[:, 0] + c * s[:, 1]], axis=1)
    darm = np.stack([-arm[:, 1], arm[:, 0]], axis=1)
    return q[:, body, :2] + arm, darm, arm * (w * w)[:, None]


def system(q, qd, t, pivot):
    """Phi (B, 9), Phi_q (B, 9, 9), Phi_t (B, 9) and gamma (B, 9) for q, qd (B, 3, 3)."""
    batch = q.shape[0]
    phi, jac, gamma = np.zeros((batch, 9)), np.zeros((batch, 9, 9)), np.zeros((batch, 9))
    for k, (bi, bj, si, sj) in enumerate(_joints(pivot)):
        pi, dai, gi = _point(q, qd, bi, si)
        pj, daj, gj = _point(q, qd, bj, sj)
        rows = slice(2 * k, 2 * k + 2)
        phi[:, rows] = pi - pj
        gamma[:, rows] = gi - gj
        for body, darm, sign in ((bi, dai, 1.0), (bj, daj, -1.0)):
            if body >= 0:
                jac[:, rows, 3 * body : 3 * body + 2] += sign * np.eye(2)
                jac[:, rows, 3 * body + 2] += sign * darm
    phi[:, 8] = q[:, 0, 2] - (THETA0 + OMEGA * t)
    jac[:, 8, 2] = 1.0
    phi_t = np.zeros((batch, 9))
    phi_t[:, 8] = -OMEGA
    return phi, jac, phi_t, gamma


def _solve(a, b):
    return np.linalg.solve(a, b[..., None])[..., 0]


def four_bar_torques(pivot, q0, dt, nsteps, tol=1e-12, max_iter=50):
    """Motor torque (B, nsteps + 1) N m of designs with rocker pivots `pivot` (B, 2) m, from the
    assembled start q0 (3, 3) of the default design; raises RuntimeError if Newton fails."""
    batch = pivot.shape[0]
    q = np.broadcast_to(q0, (batch, 3, 3)).copy()
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    mass = np.tile(np.array([[m, m, m * l * l / 12] for m, l in zip(MASSES, LENGTHS)]).reshape(-1), (batch, 1))
    forces = np.tile(np.array([[0.0, m * GRAVITY, 0.0] for m in MASSES]).reshape(-1), (batch, 1))
    torque = np.zeros((batch, nsteps + 1))
    zero = np.zeros_like(q)
    for k in range(nsteps + 1):
        t = k * dt
        if k:
            q = q + dt * qd + 0.5 * dt * dt * qdd
        for _ in range(max_iter):
            phi, jac, _, _ = system(q, zero, t, pivot)
            if np.max(np.abs(phi)) < tol:
                break
            q = q - _solve(jac, phi).reshape(q.shape)
        else:
            raise RuntimeError(f"Newton-Raphson did not converge at t = {t} s")
        phi, jac, phi_t, _ = system(q, zero, t, pivot)
        # one more Newton correction with the Jacobian the velocity solve uses (as jaxmbd does)
        x = np.linalg.solve(jac, np.stack([phi, -phi_t], axis=2))
        q, qd = q - x[..., 0].reshape(q.shape), x[..., 1].reshape(q.shape)
        gamma = system(q, qd, t, pivot)[3]
        qdd = _solve(jac, gamma).reshape(q.shape)
        lam = _solve(np.swapaxes(jac, 1, 2), forces - mass * qdd.reshape(batch, -1))
        torque[:, k] = -lam[:, 8]  # the driver's reaction: lambda . d Phi / d theta
    return torque
