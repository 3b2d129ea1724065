"""Naive NumPy baseline: Cartesian augmented formulation of a double pendulum.

This is a deliberately straightforward port (as a MATLAB-to-Python translation
would look): a plain Python loop over fixed RK4 steps, and at every
right-hand-side evaluation the full 10x10 augmented matrix

    [[M, Phi_q^T], [Phi_q, 0]] [qdd; lambda] = [Q; gamma_B]

is assembled and solved with ``np.linalg.solve``. It serves as an in-run speed
baseline for the benchmark scripts and has no JAX dependency.

Bodies i = 1, 2 with q_i = [x_i, y_i, phi_i] (centre of mass in m, angle in
rad); q = [q_1, q_2] has shape (6,). Run as a script to time it and to check it
against the independent reference in ``tests/helpers/references.py``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np


def _rot(phi):
    """Rotation matrix A(phi), shape (2, 2)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _drot(phi):
    """Derivative dA/dphi, shape (2, 2)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[-s, -c], [c, -s]])


def initial_state(l1=1.0, l2=0.7):
    """Rods horizontal along +x at rest: returns (q, qd), each shape (6,)."""
    q = np.array([0.5 * l1, 0.0, 0.0, l1 + 0.5 * l2, 0.0, 0.0])
    return q, np.zeros(6)


def make_rhs(*, l1=1.0, m1=1.0, l2=0.7, m2=0.5, g=9.81, alpha=5.0, beta=5.0):
    """Return ``rhs(y) -> yd`` for the state y = [q, qd] of shape (12,)."""
    M = np.diag([m1, m1, m1 * l1**2 / 12.0, m2, m2, m2 * l2**2 / 12.0])
    Q = np.array([0.0, -m1 * g, 0.0, 0.0, -m2 * g, 0.0])
    s1_ground = np.array([-0.5 * l1, 0.0])  # joint A on rod 1 (ground at origin)
    s1_tip = np.array([0.5 * l1, 0.0])  # joint B on rod 1
    s2_base = np.array([-0.5 * l2, 0.0])  # joint B on rod 2
    eye2 = np.eye(2)

    def rhs(y):
        q, qd = y[:6], y[6:]
        r1, phi1, r2, phi2 = q[0:2], q[2], q[3:5], q[5]
        A1, A2 = _rot(phi1), _rot(phi2)
        B1, B2 = _drot(phi1), _drot(phi2)
        w1, w2 = qd[2], qd[5]

        # Constraint violations Phi, shape (4,).
        phi = np.concatenate(
            [
                r1 + A1 @ s1_ground,
                r1 + A1 @ s1_tip - r2 - A2 @ s2_base,
            ]
        )

        # Jacobian Phi_q, shape (4, 6).
        Phi_q = np.zeros((4, 6))
        Phi_q[0:2, 0:2] = eye2
        Phi_q[0:2, 2] = B1 @ s1_ground
        Phi_q[2:4, 0:2] = eye2
        Phi_q[2:4, 2] = B1 @ s1_tip
        Phi_q[2:4, 3:5] = -eye2
        Phi_q[2:4, 5] = -(B2 @ s2_base)

        # gamma = -(Phi_q qd)_q qd, with Baumgarte stabilisation.
        gamma = np.concatenate(
            [
                A1 @ s1_ground * w1**2,
                A1 @ s1_tip * w1**2 - A2 @ s2_base * w2**2,
            ]
        )
        gamma_b = gamma - 2.0 * alpha * (Phi_q @ qd) - beta**2 * phi

        # Naive augmented solve, 10x10.
        lhs = np.zeros((10, 10))
        lhs[:6, :6] = M
        lhs[:6, 6:] = Phi_q.T
        lhs[6:, :6] = Phi_q
        sol = np.linalg.solve(lhs, np.concatenate([Q, gamma_b]))
        return np.concatenate([qd, sol[:6]])

    return rhs


def simulate_numpy(nsteps, dt, *, l1=1.0, m1=1.0, l2=0.7, m2=0.5, g=9.81, alpha=5.0, beta=5.0):
    """Integrate with classical fixed-step RK4 from the horizontal rest pose.

    ``dt`` is in s. Returns the q trajectory, shape (nsteps + 1, 6), row k at
    time k * dt, columns [x1, y1, phi1, x2, y2, phi2].
    """
    rhs = make_rhs(l1=l1, m1=m1, l2=l2, m2=m2, g=g, alpha=alpha, beta=beta)
    q0, qd0 = initial_state(l1, l2)
    y = np.concatenate([q0, qd0])
    traj = np.empty((nsteps + 1, 6))
    traj[0] = q0
    half = 0.5 * dt
    for k in range(nsteps):
        k1 = rhs(y)
        k2 = rhs(y + half * k1)
        k3 = rhs(y + half * k2)
        k4 = rhs(y + dt * k3)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        traj[k + 1] = y[:6]
    return traj


def main(nsteps=3000, dt=1e-3, repeats=3):
    """Time ``nsteps`` RK4 steps (best of ``repeats``); compare final angles to the reference.

    Prints and returns a dict with ``numpy_steps_per_s`` and the final-time
    angle error ``angle_error_vs_reference_rad`` (max over both rods).
    """
    root = Path(__file__).resolve().parent.parent
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from tests.references import double_pendulum_reference

    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        traj = simulate_numpy(nsteps, dt)
        best = min(best, time.perf_counter() - start)

    t_end = nsteps * dt
    ref = double_pendulum_reference(np.array([0.0, t_end]))
    err = max(
        abs(traj[-1, 2] - ref["theta1"][-1]),
        abs(traj[-1, 5] - ref["theta2"][-1]),
    )
    result = {
        "numpy_steps_per_s": nsteps / best,
        "nsteps": nsteps,
        "dt": dt,
        "t_end": t_end,
        "angle_error_vs_reference_rad": float(err),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    out = main()
    if not out["angle_error_vs_reference_rad"] < 1e-6:
        raise SystemExit(
            f"baseline disagrees with the reference at t = {out['t_end']} s: "
            f"{out['angle_error_vs_reference_rad']:.3e} rad"
        )
