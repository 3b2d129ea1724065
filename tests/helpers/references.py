"""Independent physics references for the jaxmbd tests.

Pure NumPy/SciPy: nothing here imports JAX or jaxmbd, so the results can be
used to check the engine without sharing any of its code.

Units are SI throughout (m, kg, s, rad).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.special import ellipk


def double_pendulum_terms(theta, omega, *, l1, m1, l2, m2, g):
    """Mass matrix and right-hand side of the double pendulum equations.

    Returns ``(M, f)`` with ``M`` of shape (2, 2) and ``f`` of shape (2,) such
    that ``M @ [alpha1, alpha2] = f`` (see :func:`double_pendulum_reference`
    for the derivation).
    """
    th1, th2 = theta
    w1, w2 = omega
    h = 0.5 * m2 * l1 * l2
    delta = th1 - th2
    c, s = np.cos(delta), np.sin(delta)
    M = np.array(
        [
            [(m1 / 3.0 + m2) * l1**2, h * c],
            [h * c, m2 * l2**2 / 3.0],
        ]
    )
    f = np.array(
        [
            -h * s * w2**2 - (0.5 * m1 + m2) * g * l1 * np.cos(th1),
            h * s * w1**2 - 0.5 * m2 * g * l2 * np.cos(th2),
        ]
    )
    return M, f


def double_pendulum_linearised(*, l1=1.0, m1=1.0, l2=0.7, m2=0.5, g=9.81):
    """Linearisation about the hanging equilibrium theta1 = theta2 = -pi/2.

    With theta_i = -pi/2 + eps_i the equations become ``M0 eps'' + K eps = 0``.
    Returns ``(M0, K)``, both of shape (2, 2) (units kg m^2 and N m / rad).
    """
    h = 0.5 * m2 * l1 * l2
    M0 = np.array([[(m1 / 3.0 + m2) * l1**2, h], [h, m2 * l2**2 / 3.0]])
    K = np.diag([(0.5 * m1 + m2) * g * l1, 0.5 * m2 * g * l2])
    return M0, K


def double_pendulum_reference(
    t_eval,
    *,
    l1=1.0,
    m1=1.0,
    l2=0.7,
    m2=0.5,
    g=9.81,
    theta0=(0.0, 0.0),
    omega0=(0.0, 0.0),
):
    r"""Reference solution of a planar double pendulum of two uniform rods.

    Rod 1 (length ``l1``, mass ``m1``) is hinged at one end to the ground at
    the origin; rod 2 (``l2``, ``m2``) is hinged at one end to the far end of
    rod 1. Each rod has polar moment ``J = m l^2 / 12`` about its centre of
    mass. Gravity ``g`` acts along -y. The coordinates are the absolute rod
    angles theta1, theta2, counter-clockwise from the global +x axis
    (theta = 0: horizontal along +x; hanging: theta = -pi/2).

    Derivation (Lagrange). With ``u_i = (cos th_i, sin th_i)`` and
    ``Delta = th1 - th2`` the centres of mass are

        r1 = l1/2 u1,            r2 = l1 u1 + l2/2 u2,
        |v1|^2 = l1^2/4 w1^2,    |v2|^2 = l1^2 w1^2 + l2^2/4 w2^2
                                          + l1 l2 w1 w2 cos(Delta).

    T = 1/2 (m1 |v1|^2 + J1 w1^2 + m2 |v2|^2 + J2 w2^2) = 1/2 w^T M(th) w with

        M11 = (m1/3 + m2) l1^2,  M22 = m2 l2^2 / 3,
        M12 = M21 = h cos(Delta),   h = m2 l1 l2 / 2,

    and V = m1 g y1 + m2 g y2 = (m1/2 + m2) g l1 sin th1 + m2 g l2/2 sin th2.
    d/dt(dT/dw_i) - dT/dth_i + dV/dth_i = 0 gives

        M11 a1 + M12 a2 + h sin(Delta) w2^2 = -(m1/2 + m2) g l1 cos th1
        M21 a1 + M22 a2 - h sin(Delta) w1^2 = -m2 g l2/2 cos th2

    (Coriolis/centripetal terms ``+h sin(Delta) w2^2`` and
    ``-h sin(Delta) w1^2``; gravity terms on the right-hand side).
    Integrated with DOP853 at rtol = atol = 1e-13.

    Parameters
    ----------
    t_eval : array_like, shape (n,)
        Increasing output times in s, starting at or after t = 0.
    theta0, omega0 : pair of float
        Initial absolute angles (rad) and angular velocities (rad/s) at t = 0.

    Returns
    -------
    dict of ndarray, each of shape (n,)
        ``theta1, theta2`` (rad), ``omega1, omega2`` (rad/s), centre-of-mass
        coordinates ``x1, y1, x2, y2`` (m) and total ``energy`` (J,
        kinetic + potential with potential ``m g y``).
    """
    t_eval = np.asarray(t_eval, dtype=float)
    params = dict(l1=l1, m1=m1, l2=l2, m2=m2, g=g)

    def rhs(_t, y):
        M, f = double_pendulum_terms(y[:2], y[2:], **params)
        return np.concatenate([y[2:], np.linalg.solve(M, f)])

    y0 = np.array([theta0[0], theta0[1], omega0[0], omega0[1]], dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or t_eval[0] < 0.0:
        raise ValueError("t_eval must be a non-empty 1-D array of times >= 0")
    if t_eval[-1] == 0.0:  # solve_ivp returns nothing for an empty span
        states = np.repeat(y0[:, None], t_eval.size, axis=1)
    else:
        sol = solve_ivp(
            rhs,
            (0.0, float(t_eval[-1])),
            y0,
            method="DOP853",
            t_eval=t_eval,
            rtol=1e-13,
            atol=1e-13,
        )
        if not sol.success:
            raise RuntimeError(f"reference integration failed: {sol.message}")
        states = sol.y
    th1, th2, w1, w2 = states

    c1, s1, c2, s2 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2)
    x1, y1 = 0.5 * l1 * c1, 0.5 * l1 * s1
    x2, y2 = l1 * c1 + 0.5 * l2 * c2, l1 * s1 + 0.5 * l2 * s2

    J1, J2 = m1 * l1**2 / 12.0, m2 * l2**2 / 12.0
    v1sq = 0.25 * l1**2 * w1**2
    v2sq = l1**2 * w1**2 + 0.25 * l2**2 * w2**2 + l1 * l2 * w1 * w2 * np.cos(th1 - th2)
    kinetic = 0.5 * (m1 * v1sq + J1 * w1**2 + m2 * v2sq + J2 * w2**2)
    potential = g * (m1 * y1 + m2 * y2)

    return {
        "theta1": th1,
        "theta2": th2,
        "omega1": w1,
        "omega2": w2,
        "x1": x1,
        "y1": y1,
        "x2": x2,
        "y2": y2,
        "energy": kinetic + potential,
    }


def simple_pendulum_period(l_com, m, J, g, amplitude):
    """Exact period (s) of a compound pendulum released from rest.

    The pivot is at distance ``l_com`` (m) from the centre of mass, ``J``
    (kg m^2) is the polar moment about the centre of mass, ``amplitude`` (rad)
    is the release angle from the downward vertical, |amplitude| < pi.
    With I = J + m l_com^2 and w0^2 = m g l_com / I,

        T = 4 K(k) / w0,   k = sin(amplitude / 2),

    where K is the complete elliptic integral of the first kind. SciPy's
    ``ellipk`` takes the parameter m = k^2, not the modulus k.
    """
    inertia = J + m * l_com**2
    omega0 = np.sqrt(m * g * l_com / inertia)
    k = np.sin(0.5 * amplitude)
    return 4.0 * ellipk(k**2) / omega0
