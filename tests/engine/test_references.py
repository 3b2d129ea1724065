"""Self-checks of the independent physics references in ``references.py``."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

from helpers.references import (
    double_pendulum_linearised,
    double_pendulum_reference,
    simple_pendulum_period,
)

PARAMS = dict(l1=1.0, m1=1.0, l2=0.7, m2=0.5, g=9.81)


def _energy_scale(l1, m1, l2, m2, g):
    """Potential-energy drop (J) from horizontal to hanging: a natural scale."""
    return g * (0.5 * m1 * l1 + m2 * (l1 + 0.5 * l2))


def test_energy_conserved_default_release():
    """Released from rest horizontal, E(t) = E(0) = 0 to < 1e-10 relative."""
    t = np.linspace(0.0, 3.0, 3001)
    ref = double_pendulum_reference(t)
    drift = np.max(np.abs(ref["energy"] - ref["energy"][0]))
    assert abs(ref["energy"][0]) < 1e-14
    assert drift / _energy_scale(**PARAMS) < 1e-10
    # The motion is far from trivial: most of the scale is exchanged.
    assert np.ptp(ref["y2"]) > 1.0


def test_energy_conserved_general_release():
    """Same check for a non-zero-energy release, relative to |E(0)|."""
    t = np.linspace(0.0, 3.0, 3001)
    ref = double_pendulum_reference(t, theta0=(0.4, -1.1), omega0=(2.0, -3.0))
    e0 = ref["energy"][0]
    assert abs(e0) > 1.0
    assert np.max(np.abs(ref["energy"] - e0)) / abs(e0) < 1e-10


def test_initial_state_and_kinematics():
    ref = double_pendulum_reference(np.array([0.0]))
    np.testing.assert_allclose(
        [ref["x1"][0], ref["y1"][0], ref["x2"][0], ref["y2"][0]],
        [0.5, 0.0, 1.35, 0.0],
        atol=1e-15,
    )
    t = np.linspace(0.0, 2.0, 201)
    ref = double_pendulum_reference(t)
    # Rod lengths are preserved: pivot-to-COM distances.
    np.testing.assert_allclose(np.hypot(ref["x1"], ref["y1"]), 0.5, atol=1e-14)
    xe, ye = 2.0 * ref["x1"], 2.0 * ref["y1"]
    np.testing.assert_allclose(np.hypot(ref["x2"] - xe, ref["y2"] - ye), 0.35, atol=1e-14)


def test_linearised_matrices_from_energies():
    """M0 and K agree with finite differences of the hand-written T and V."""
    l1, m1, l2, m2, g = (PARAMS[k] for k in ("l1", "m1", "l2", "m2", "g"))
    M0, K = double_pendulum_linearised(**PARAMS)

    def potential(eps):
        th = -0.5 * np.pi + eps
        y1 = 0.5 * l1 * np.sin(th[0])
        y2 = l1 * np.sin(th[0]) + 0.5 * l2 * np.sin(th[1])
        return g * (m1 * y1 + m2 * y2)

    h = 1e-4
    K_fd = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * h, np.eye(2)[j] * h
            K_fd[i, j] = (
                potential(ei + ej) - potential(ei - ej) - potential(-ei + ej) + potential(-ei - ej)
            ) / (4 * h * h)
    np.testing.assert_allclose(K_fd, K, rtol=1e-6, atol=1e-8)

    # Kinetic energy at the hanging pose from COM velocities, w -> 1/2 w^T M0 w.
    def kinetic(w):
        u1 = np.array([np.cos(-0.5 * np.pi), np.sin(-0.5 * np.pi)])
        n1 = np.array([-u1[1], u1[0]])
        v1 = 0.5 * l1 * w[0] * n1
        v2 = l1 * w[0] * n1 + 0.5 * l2 * w[1] * n1
        return 0.5 * (
            m1 * v1 @ v1 + m1 * l1**2 / 12 * w[0] ** 2 + m2 * v2 @ v2 + m2 * l2**2 / 12 * w[1] ** 2
        )

    for w in ([1.0, 0.0], [0.0, 1.0], [0.7, -1.3]):
        w = np.array(w)
        assert kinetic(w) == pytest.approx(0.5 * w @ M0 @ w, rel=1e-14)


@pytest.mark.parametrize("mode", [0, 1])
def test_small_amplitude_normal_modes(mode):
    """Tiny motions about the hanging pose follow eps * v * cos(w t).

    ``w^2`` and ``v`` are the generalised eigenpairs of ``K v = w^2 M0 v``;
    the measured frequency (from zero crossings) must match ``w``.
    """
    M0, K = double_pendulum_linearised(**PARAMS)
    w2, vecs = eigh(K, M0)
    omega = np.sqrt(w2[mode])
    v = vecs[:, mode] / np.max(np.abs(vecs[:, mode]))

    eps = 1e-4
    period = 2 * np.pi / omega
    t = np.linspace(0.0, 10 * period, 20001)
    ref = double_pendulum_reference(
        t, theta0=(-0.5 * np.pi + eps * v[0], -0.5 * np.pi + eps * v[1])
    )
    dev = np.stack([ref["theta1"], ref["theta2"]]) + 0.5 * np.pi

    # Whole trajectory follows the single-mode solution (nonlinear error ~ eps^3).
    expected = eps * v[:, None] * np.cos(omega * t)
    assert np.max(np.abs(dev - expected)) < 1e-3 * eps

    # Frequency from interpolated downward zero crossings of the larger component.
    x = dev[np.argmax(np.abs(v))]
    idx = np.nonzero((x[:-1] > 0) & (x[1:] <= 0))[0]
    tc = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    measured = 2 * np.pi / np.mean(np.diff(tc))
    assert measured == pytest.approx(omega, rel=1e-6)


def test_pendulum_period_small_amplitude_limit():
    l_com, m, J, g = 0.5, 1.0, 1.0 / 12.0, 9.81
    linear = 2 * np.pi * np.sqrt((J + m * l_com**2) / (m * g * l_com))
    assert simple_pendulum_period(l_com, m, J, g, 1e-6) == pytest.approx(linear, rel=1e-12)
    # Second-order correction T = T0 (1 + a^2/16 + ...).
    a = 0.05
    assert simple_pendulum_period(l_com, m, J, g, a) == pytest.approx(
        linear * (1 + a**2 / 16 + 11 * a**4 / 3072), rel=1e-9
    )


@pytest.mark.parametrize("amplitude", [0.3, 1.5, 2.8])
def test_pendulum_period_matches_integration(amplitude):
    """Elliptic-integral period equals the time between velocity reversals."""
    l_com, m, J, g = 0.35, 0.5, 0.5 * 0.7**2 / 12.0, 9.81
    w0sq = m * g * l_com / (J + m * l_com**2)

    def reversal(_t, y):
        return y[1]

    reversal.direction = 1.0  # omega goes - to + at the opposite extreme
    reversal.terminal = True
    sol = solve_ivp(
        lambda _t, y: [y[1], -w0sq * np.sin(y[0])],
        (0.0, 100.0),
        [amplitude, 0.0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        events=reversal,
    )
    half_period = sol.t_events[0][0]
    expected = simple_pendulum_period(l_com, m, J, g, amplitude)
    assert 2 * half_period == pytest.approx(expected, rel=1e-9)
