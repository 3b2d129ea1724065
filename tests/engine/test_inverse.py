"""Inverse dynamics against Newton-Euler closed forms and the power balance.

The driver reaction is the torque (force) that the driver applies to its body along the driven
coordinate; joint reactions are the forces and torques (about the centre of mass) that each
constraint applies to each of its bodies."""

import math

import numpy as np
import pytest

import jaxmbd
from helpers import driven_pendulum

G = 9.81
AMP, OMEGA, OFFSET = 0.6, 3.0, -1.2  # phi(t) = OFFSET + AMP sin(OMEGA t)
LENGTH, MASS = 0.8, 1.3
# Torques/forces of O(1..10) from positions solved to 1e-12 and exact driver derivatives.
INV_TOL = 1e-9
# Forward dynamics of the driven (zero-dof) pendulum follows the driver to RK4 accuracy.
FWD_TOL = 1e-6


def motion(t):
    s, c = np.sin(OMEGA * t), np.cos(OMEGA * t)
    return OFFSET + AMP * s, AMP * OMEGA * c, -AMP * OMEGA**2 * s


def analytic(t, d, inertia):
    """Torque about the pivot needed for phi(t), and the hinge force on the rod: m a - m g."""
    phi, phid, phidd = motion(t)
    tau = (inertia + MASS * d**2) * phidd + MASS * G * d * np.cos(phi)
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    n = np.stack([-np.sin(phi), np.cos(phi)], -1)
    acc = d * (phidd[:, None] * n - phid[:, None] ** 2 * u)
    force = MASS * acc - MASS * np.array([0.0, -G])
    return tau, force, u


@pytest.fixture(scope="module")
def pendulum():
    return driven_pendulum(LENGTH, MASS, jaxmbd.Sine(amplitude=AMP, omega=OMEGA, offset=OFFSET), gravity=G)


def test_driven_pendulum_torque_and_hinge_force(pendulum):
    model, d, inertia = pendulum
    sol = jaxmbd.kinematics(model, 2.0, 0.01)
    t = np.asarray(sol.t)
    tau, force, u = analytic(t, d, inertia)
    phi = motion(t)[0]
    np.testing.assert_allclose(sol.q[:, 0, 2], phi, atol=1e-12)
    assert sol.driver_names == ("motor",)
    np.testing.assert_allclose(sol.driver_reactions[:, 0], tau, rtol=0, atol=INV_TOL)
    names = sol.reaction_names
    hinge, motor = names.index("hinge"), names.index("motor")
    on_rod = np.asarray(sol.reactions[:, hinge, 1])  # the rod is the hinge's second body
    np.testing.assert_allclose(on_rod[:, :2], force, rtol=0, atol=INV_TOL)
    # its torque about the centre: arm from the centre to the pivot, -d u, crossed with F
    arm = -d * u
    np.testing.assert_allclose(on_rod[:, 2], arm[:, 0] * force[:, 1] - arm[:, 1] * force[:, 0], atol=INV_TOL)
    np.testing.assert_allclose(sol.reactions[:, hinge, 0, :2], -force, atol=INV_TOL)  # on the ground
    # the driver's reaction entry: a pure torque on the rod
    np.testing.assert_allclose(sol.reactions[:, motor, 0], np.stack([0 * tau, 0 * tau, tau], -1), atol=INV_TOL)
    # the hinge force in the rod's frame: F_local = A(phi)^T F
    local = np.stack([np.sum(force * u, -1), force[:, 1] * u[:, 0] - force[:, 0] * u[:, 1]], -1)
    np.testing.assert_allclose(sol.reactions_local[:, hinge, 1, :2], local, atol=INV_TOL)
    # jaxmbd.inverse_dynamics along the same motion gives the same torques
    inv = jaxmbd.inverse_dynamics(model, sol.t, sol.q, sol.qd, sol.qdd)
    np.testing.assert_allclose(inv["driver_reactions"][:, 0], tau, atol=INV_TOL)
    assert np.max(inv["residual"]) < 1e-10


def test_driven_pendulum_forward_dynamics_torque(pendulum):
    """A zero-dof model integrated forward: the driver's multiplier gives the same torque."""
    model, d, inertia = pendulum
    q0, qd0, ok = jaxmbd.assemble(model)  # the builder's qd0 = 0 is not the driver's rate
    assert bool(ok)
    np.testing.assert_allclose(qd0[0, 2], AMP * OMEGA, atol=1e-12)
    sol = jaxmbd.simulate(model, 1.0, 1e-3, state0=jaxmbd.State(q0, qd0), save_every=20)
    tau, _, _ = analytic(np.asarray(sol.t), d, inertia)
    np.testing.assert_allclose(sol.q[:, 0, 2], motion(np.asarray(sol.t))[0], atol=FWD_TOL)
    np.testing.assert_allclose(sol.driver_reactions[:, 0], tau, rtol=0, atol=FWD_TOL * 10)


def _energy_rate(model, q, qd, qdd):
    """d/dt (T + V) = sum M qd qdd - sum m g . v, from the motion alone."""
    mdiag = np.asarray(model.mass_diagonal())
    ns = q.shape[0]
    kinetic_rate = np.sum(mdiag * np.asarray(qd).reshape(ns, -1) * np.asarray(qdd).reshape(ns, -1), 1)
    grav = np.asarray(model.gravity)
    potential_rate = -np.sum(np.asarray(model.mass) * np.einsum("sbi,i->sb", np.asarray(qd)[:, :, :2], grav), 1)
    return kinetic_rate + potential_rate


def test_four_bar_power_balance():
    """Closed loop: the motor's power tau * omega equals d/dt (kinetic + potential energy)."""
    omega = 2 * math.pi
    model = jaxmbd.models.four_bar(omega=omega, masses=(1.0, 2.0, 1.5))
    sol = jaxmbd.kinematics(model, 1.0, 1e-3)
    inv = jaxmbd.inverse_dynamics(model, sol.t, sol.q, sol.qd, sol.qdd)
    tau = np.asarray(inv["driver_reactions"][:, 0])
    power = tau * omega
    rate = _energy_rate(model, sol.q, sol.qd, sol.qdd)
    assert np.ptp(power) > 1.0  # the motor does real, varying work
    np.testing.assert_allclose(power, rate, rtol=0, atol=INV_TOL * 10)
    # the same from central differences of the sampled energy (no accelerations involved)
    e = jaxmbd.energy(model, sol)["total"]
    fd = (np.asarray(e[2:]) - np.asarray(e[:-2])) / 2e-3
    np.testing.assert_allclose(power[1:-1], fd, rtol=0, atol=1e-4 * np.max(np.abs(power)))
    np.testing.assert_allclose(sol.driver_reactions[:, 0], tau, atol=INV_TOL)
    assert np.max(inv["residual"]) < 1e-10


def test_forward_multipliers_equal_inverse_dynamics():
    """lambda from the forward solve (Schur complement) and from inverse dynamics (least squares
    on Phi_q^T lambda = Q - M qdd) along the same simulated motion of a 2-dof system."""
    model = jaxmbd.models.double_pendulum(theta1=-0.3, theta2=0.5)
    sol = jaxmbd.simulate(model, 0.5, 1e-3, save_every=25)
    inv = jaxmbd.inverse_dynamics(model, sol.t, sol.q, sol.qd, sol.qdd)
    scale = np.max(np.abs(sol.lam))
    np.testing.assert_allclose(inv["lam"], sol.lam, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(inv["reactions"], sol.reactions, rtol=0, atol=1e-10 * scale)
    assert np.max(inv["residual"]) < 1e-10 * scale
