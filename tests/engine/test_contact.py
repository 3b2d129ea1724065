"""Contact dynamics against independent truth: restitution against the 1-dof impact ODE (scipy
DOP853) and the laws' published coefficient-of-restitution relations, energy lost only in
contact, a block sliding to rest as Coulomb friction predicts, reverse-mode gradients against
central finite differences, model-file round trip and builder validation."""

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxmbd
from jaxmbd._contact import contact_forces, ground_reaction

M, R, K, N_EXP, G = 1.0, 0.05, 1.0e6, 1.5, 9.81
INERTIA = 0.4 * M * R**2


def ball(builder, name, law, damping, y0, vy0=0.0, x0=0.0):
    """A ball whose rotation is held (no friction here, so phi plays no part)."""
    builder.body(name, M, INERTIA, q=(x0, y0, 0.0), qd=(0.0, vy0, 0.0))
    builder.absolute(name, fix=("phi",), name=f"{name}_phi")
    return builder.ground_contact(name, (0.0, 0.0), R, K, N_EXP, law=law, damping=damping, name=f"{name}_floor")


def impact_restitution(law, p, v0, mass=M):
    """Truth: measured restitution of the 1-dof impact m d'' = -F(d, d'), d(0) = 0, d'(0) = v0,
    integrated by scipy DOP853 to separation (F written out here, independently of jaxmbd)."""

    def force(d, v):
        if d <= 0:
            return 0.0
        c = {"hunt-crossley": p, "lankarani-nikravesh": 0.75 * (1 - p * p) / v0, "flores": 1.6 * (1 - p) / (p * v0)}[law]
        return max(K * d**N_EXP * (1 + c * v), 0.0)

    def separation(t, y):
        return y[0] if t > 0 else 1.0

    separation.terminal, separation.direction = True, -1
    sol = solve_ivp(lambda t, y: [y[1], -force(y[0], y[1]) / mass], (0, 1), [0.0, v0], method="DOP853",
                    rtol=1e-12, atol=1e-15, events=separation, max_step=1e-4)
    return -sol.y_events[0][0][1] / v0


# restitution ------------------------------------------------------------------------------------
V0, GAP = 2.0, 1e-4
T_IMPACT, DT_IMPACT, SAVE_IMPACT = 0.0175, 1e-5, 125  # contacts last 11.3 ms (e = 0.9) to 15.1 ms (e = 0.3)
E_VALUES = np.array([0.3, 0.5, 0.9, 0.95])  # LN and Flores restitution e
CHI_VALUES = np.array([0.05, 0.1, 0.2, 0.4])  # Hunt-Crossley chi (s/m)
M_DISC = (1.0, 3.0)  # the two discs of the circle-circle collision (kg)
# jaxmbd (RK4, dt = 10 us) against the scipy 1-dof truth (measured ~1e-9).
RESTITUTION_TOL = 1e-6


def impact_model():
    """Balls falling at V0 without gravity on LN, Flores and Hunt-Crossley ground contacts, and
    disc a (Flores) hitting disc b at rest head-on through a circle-circle contact."""
    b = jaxmbd.ModelBuilder(gravity=(0.0, 0.0))
    for i, law in enumerate(("lankarani-nikravesh", "flores", "hunt-crossley")):
        ball(b, law, law, 0.5, R + GAP, -V0, x0=float(i))
    for name, m, x, vx in (("a", M_DISC[0], 10.0 - 2 * R - GAP, V0), ("b", M_DISC[1], 10.0, 0.0)):
        b.body(name, m, 0.5 * m * R**2, q=(x, 1.0, 0.0), qd=(vx, 0.0, 0.0))
        b.absolute(name, fix=("phi",), name=f"{name}_phi")
    b.circle_contact(("a", "b"), ((0.0, 0.0), (0.0, 0.0)), (R, R), K, N_EXP, law="flores", damping=0.5, name="discs")
    return b.build()


def with_damping(model, e, chi):
    return eqx.tree_at(lambda m: [m.forces[i].damping for i in range(4)], model, [e, e, chi, e])


@pytest.fixture(scope="module")
def impacts():
    model = impact_model()
    run = lambda e, chi: jaxmbd.simulate(with_damping(model, e, chi), T_IMPACT, DT_IMPACT, save_every=SAVE_IMPACT)
    sols = jax.jit(jax.vmap(run))(jnp.asarray(E_VALUES), jnp.asarray(CHI_VALUES))
    return model, sols


def test_restitution_matches_impact_ode(impacts):
    _, sols = impacts
    rebound = np.asarray(sols.qd[:, -1, :3, 1]) / V0
    for k, (e, chi) in enumerate(zip(E_VALUES, CHI_VALUES)):
        for j, (law, p) in enumerate((("lankarani-nikravesh", e), ("flores", e), ("hunt-crossley", chi))):
            assert rebound[k, j] == pytest.approx(impact_restitution(law, p, V0), abs=RESTITUTION_TOL), (law, p)


def test_restitution_against_published_relations(impacts):
    """LN (1990) derive their damping for e near 1; Flores et al. (2011) for any e. Measured
    |e_eff - e|: LN 0.013 at e = 0.9, 0.0035 at 0.95, 0.23 at 0.5; Flores 0.006 at 0.9, 0.003 at
    0.95, 0.030 at 0.5, 0.044 at 0.3 (their hysteresis-loop approximation). The tolerances:"""
    _, sols = impacts
    rebound = np.asarray(sols.qd[:, -1, :2, 1]) / V0
    near_one = E_VALUES >= 0.9
    assert np.all(np.abs(rebound[near_one, 0] - E_VALUES[near_one]) < 0.015)  # LN, e >= 0.9
    assert np.all(np.abs(rebound[near_one, 1] - E_VALUES[near_one]) < 0.01)  # Flores, e >= 0.9
    assert np.all(np.abs(rebound[:, 1] - E_VALUES) < 0.05)  # Flores over the whole range
    assert rebound[1, 0] - 0.5 > 0.2  # LN is far off at e = 0.5: its relation needs e near 1


def test_circle_contact_collision(impacts):
    """Free two-disc collision: momentum conserved, relative restitution as the 1-dof ODE with
    the reduced mass (mass-independent for Flores), equal and opposite forces."""
    model, sols = impacts
    va, vb = np.asarray(sols.qd[:, -1, 3, 0]), np.asarray(sols.qd[:, -1, 4, 0])
    np.testing.assert_allclose(M_DISC[0] * va + M_DISC[1] * vb, M_DISC[0] * V0, rtol=1e-10)
    mu = M_DISC[0] * M_DISC[1] / sum(M_DISC)
    for k, e in enumerate(E_VALUES):
        assert (vb[k] - va[k]) / V0 == pytest.approx(impact_restitution("flores", e, V0, mu), abs=RESTITUTION_TOL)


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_run_continues_from_its_final_state(impacts):
    """Split during the e = 0.9 impacts and continued from `final_state`, the run repeats the
    unsplit one (contact memory and work carried in the `State`); restarted from q and qd alone,
    the contacts forget their approach velocity and the rebound differs."""
    model, sols = impacts
    model = with_damping(model, E_VALUES[2], CHI_VALUES[2])
    whole = jax.tree_util.tree_map(lambda x: x[2], sols)
    force = np.asarray(contact_forces(model, whole)["flores_floor"][0][:, 1])
    k = int(np.flatnonzero(force > 0)[0]) + 1  # a saved time inside the impact
    assert force[k] > 0 and k < len(force) - 1
    t_split = float(whole.t[k])
    first = jaxmbd.simulate(model, t_split, DT_IMPACT, save_every=SAVE_IMPACT)
    state = first.final_state
    assert state.memory.shape == (3,) and float(state.work) != 0.0
    rest = jaxmbd.simulate(model, T_IMPACT, DT_IMPACT, t0=t_split, state0=state, save_every=SAVE_IMPACT)
    for field in ("q", "qd", "work", "contact_memory"):
        np.testing.assert_allclose(getattr(rest, field), getattr(whole, field)[k:], rtol=1e-9, atol=1e-12, err_msg=field)
    forgetful = jaxmbd.simulate(model, T_IMPACT, DT_IMPACT, t0=t_split, state0=jaxmbd.State(state.q, state.qd),
                                save_every=SAVE_IMPACT, throw=False)  # fmt: skip
    assert np.max(np.abs(np.asarray(forgetful.qd[-1] - whole.qd[-1]))) > 1e-3


def test_memory_and_contact_forces(impacts):
    """The approach velocity is V0 while in contact and the rate again after separation; the
    post-processed contact force equals m qdd (the only force on a ball without gravity)."""
    model, sols = impacts
    model = with_damping(model, E_VALUES[2], CHI_VALUES[2])
    sol = jax.tree_util.tree_map(lambda x: x[2], sols)  # e = 0.9
    forces = contact_forces(model, sol)
    force, point = forces["flores_floor"]
    in_contact = np.asarray(force[:, 1]) > 0
    assert in_contact.sum() >= 5 and not in_contact[-1]
    memory = np.asarray(sol.contact_memory)  # (ns, 3): LN ball, Flores ball, discs
    np.testing.assert_allclose(memory[in_contact, 1], V0, rtol=1e-9)
    np.testing.assert_allclose(memory[-1, :2], -np.asarray(sol.qd[-1, :2, 1]), rtol=1e-12)
    np.testing.assert_allclose(force, M * np.asarray(sol.qdd[:, 1, :2]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(point[:, 1], 0.0, atol=1e-15)
    np.testing.assert_allclose(point[:, 0], 1.0, atol=1e-15)
    total, cop = ground_reaction(model, sol, bodies=["flores"])
    np.testing.assert_allclose(total, force, rtol=0, atol=0)
    np.testing.assert_allclose(np.asarray(cop)[in_contact], 1.0, rtol=1e-12)
    assert np.all(np.isnan(np.asarray(cop)[~in_contact]))
    on_a, _ = forces["discs"]
    np.testing.assert_allclose(on_a, M_DISC[1] * np.asarray(sol.qdd[:, 4, :2]), rtol=1e-9, atol=1e-9)


# energy and friction ----------------------------------------------------------------------------
H_DROP, V_SLIDE, MU, V_S = 0.1, 1.0, 0.5, 0.01
T_GROUND, DT_GROUND, SAVE_GROUND = 0.3, 1e-4, 10
D_REST = (M * G / K) ** (1 / N_EXP)  # static penetration of a block on the ground (m)
# Energy error (J) of RK4 at dt = 0.1 ms through an impact at 1.4 m/s (impact energy 0.98 J):
# measured 1.7e-6 J for Hertz (the d^1.5 onset lowers RK4's order), ~1e-12 J outside contact.
ENERGY_TOL = 1e-5


def ground_model():
    """Balls dropped from H_DROP on Hertz and Hunt-Crossley contacts; blocks sliding at V_SLIDE
    on tanh and viscous friction and a disc, resting on the ground at their static penetration."""
    b = jaxmbd.ModelBuilder(gravity=(0.0, -G))
    ball(b, "hertz", "hertz", None, R + H_DROP)
    ball(b, "hc", "hunt-crossley", 0.3, R + H_DROP, x0=1.0)
    for i, friction in enumerate(("tanh", "viscous")):
        name = f"block_{friction}"
        b.body(name, M, INERTIA, q=(2.0 + i, R - D_REST, 0.0), qd=(V_SLIDE, 0.0, 0.0))
        b.absolute(name, fix=("phi",), name=f"{name}_phi")  # a block that slides without tipping
        b.ground_contact(name, (0.0, 0.0), R, K, N_EXP, damping=1.0, mu=MU, smoothing=V_S, friction=friction, name=name)
    # a free disc thrown sliding without spin: friction spins it up until it rolls
    b.body("disc", M, 0.5 * M * R**2, q=(5.0, R - D_REST, 0.0), qd=(V_SLIDE, 0.0, 0.0))
    b.ground_contact("disc", (0.0, 0.0), R, K, N_EXP, damping=1.0, mu=MU, smoothing=V_S, name="disc")
    return b.build()


@pytest.fixture(scope="module")
def ground():
    model = ground_model()
    return model, jaxmbd.simulate(model, T_GROUND, DT_GROUND, save_every=SAVE_GROUND)


def ball_energy(sol, body):
    """Kinetic + gravity + Hertz potential K d^(n+1)/(n+1) of one ball (J), from the state alone."""
    y, vy = np.asarray(sol.q[:, body, 1]), np.asarray(sol.qd[:, body, 1])
    d = np.maximum(R - y, 0.0)
    return 0.5 * M * vy**2 + M * G * y + K * d ** (N_EXP + 1) / (N_EXP + 1), d > 0


def test_energy_conserved_through_hertz_impact(ground):
    _, sol = ground
    energy, contact = ball_energy(sol, 0)
    assert contact.any() and not contact[-1]
    assert np.max(np.abs(energy - energy[0])) < ENERGY_TOL
    last = np.flatnonzero(contact)[-1]
    # it bounces back to the drop height (apex sampled to within 1 ms: g dt^2 / 2 = 5e-6 m)
    assert float(np.max(sol.q[last:, 0, 1])) == pytest.approx(R + H_DROP, abs=1e-5)


def test_energy_lost_only_in_contact(ground):
    model, sol = ground
    energy, contact = ball_energy(sol, 1)
    first, last = np.flatnonzero(contact)[[0, -1]]
    before, after = energy[: first - 1], energy[last + 2 :]
    assert np.ptp(before) < ENERGY_TOL and np.ptp(after) < ENERGY_TOL
    assert before[0] - after[0] > 0.1 * (before[0] - M * G * R)  # a tenth of the impact energy is lost
    assert np.all(np.diff(energy[first - 1 : last + 2]) < ENERGY_TOL)  # never gained in contact
    # the engine's balance: the contact's non-conservative power accounts for the loss
    assert np.max(np.abs(np.asarray(jaxmbd.energy(model, sol)["balance"]))) < ENERGY_TOL


@pytest.mark.parametrize("body, friction", [(2, "tanh"), (3, "viscous")])
def test_block_slides_to_rest_as_coulomb_predicts(ground, body, friction):
    """Coulomb: distance v0^2/(2 mu g), time v0/(mu g). The smoothing adds, exactly for
    m v' = -mu m g s(v): pi^2 v_s^2/(12 mu g) (tanh) or v_s^2/(2 mu g) (viscous) to the distance;
    the time to slow down to v_s is the quadrature of dv/(mu g s(v)) from v_s to v0."""
    from scipy.integrate import quad

    _, sol = ground
    coulomb = V_SLIDE**2 / (2 * MU * G)
    extra = {"tanh": math.pi**2 * V_S**2 / (12 * MU * G), "viscous": V_S**2 / (2 * MU * G)}[friction]
    shape = {"tanh": lambda v: math.tanh(v / V_S), "viscous": lambda v: min(v / V_S, 1.0)}[friction]
    distance = float(sol.q[-1, body, 0] - sol.q[0, body, 0])
    assert distance == pytest.approx(coulomb + extra, abs=0.05 * extra)
    assert abs(distance - coulomb) > 0.5 * extra  # the check resolves the smoothing's share
    t_slow = quad(lambda v: 1.0 / (MU * G * shape(v)), V_S, V_SLIDE)[0]
    t_measured = float(sol.t[np.argmax(np.asarray(sol.qd[:, body, 0]) < V_S)])
    assert t_measured == pytest.approx(t_slow, abs=DT_GROUND * SAVE_GROUND)
    assert (V_SLIDE - V_S) / (MU * G) - 1e-12 <= t_slow <= V_SLIDE / (MU * G)  # Coulomb's v0/(mu g)
    assert abs(float(sol.qd[-1, body, 0])) < 1e-6 and abs(float(sol.qd[-1, body, 1])) < 1e-6


# gradients --------------------------------------------------------------------------------------
T_GRAD = 0.2  # a Flores ball dropped from 5 cm hits at 0.10 s, leaves at 0.11 s, loss y(T_GRAD)
P0 = np.array([1.0, 0.7, 0.05])  # K / 1e6, e, drop height (m)
FD_STEP = 1e-5  # relative step of the central differences
# Converged gradient: dy/dh from central differences (relative steps 1e-4, 1e-3) of kvaerno5 at
# rtol = atol = 1e-11, 1e-12 and 1e-13, which agree to 2e-6; dy/dK and dy/de from its autodiff at
# 1e-12 and 1e-13, which those differences confirm to 1e-4:
# dy/dK = 3.30e-11 m/(N/m^1.5), dy/de = 0.0962 m, dy/dh = 0.7687.
TRUE_GRADIENT = np.array([3.2997e-5, 9.61781e-2, 0.768712])


def grad_model():
    b = jaxmbd.ModelBuilder(gravity=(0.0, -G))
    return ball(b, "ball", "flores", 0.7, R + P0[2]).build()


def drop_loss(p, **options):
    """Height (m) of the ball at T_GRAD for p = [K / 1e6, e, drop height m]."""
    base = grad_model()
    model = eqx.tree_at(
        lambda m: (m.forces[0].stiffness, m.forces[0].damping, m.q0),
        base, (p[0] * 1e6, p[1], base.q0.at[0, 1].set(R + p[2])),
    )
    return jaxmbd.simulate(model, T_GRAD, **options).q[-1, 0, 1]


def gradients(fd_step=FD_STEP, **options):
    """(reverse-mode gradient, central differences of the same simulation, relative step
    `fd_step`) at P0."""
    loss = jax.jit(lambda p: drop_loss(p, **options))
    ad = np.asarray(jax.jit(jax.grad(lambda p: drop_loss(p, **options)))(jnp.asarray(P0)))
    fd = []
    for i in range(3):
        h = np.zeros(3)
        h[i] = fd_step * P0[i]
        fd.append((float(loss(jnp.asarray(P0 + h))) - float(loss(jnp.asarray(P0 - h)))) / (2 * h[i]))
    return ad, np.asarray(fd)


@pytest.mark.slow
def test_gradient_fixed_step_rk4():
    """RK4 at dt = 0.2 ms (57 steps in contact): autodiff equals the differences of the same
    discrete simulation (measured <= 1e-6), but the discrete map's sensitivity to K is 16 % off the
    converged one (first-order convergence in dt through the d^1.5 onset; measured: wrong sign at
    dt = 1 ms, 16 % at 0.2 ms, 4.5 % at 0.05 ms), while e and h are within 1 %."""
    ad, fd = gradients(dt=2e-4, save_every=int(round(T_GRAD / 2e-4)), throw=False)
    np.testing.assert_allclose(ad, fd, rtol=1e-5)
    error = np.abs(ad - TRUE_GRADIENT) / np.abs(TRUE_GRADIENT)
    assert error[0] > 0.05 and np.all(error[1:] < 0.01)


@pytest.mark.slow
def test_gradient_stiff_adaptive_kvaerno5():
    """kvaerno5 at rtol = atol = 1e-12: autodiff against central differences of relative step
    1e-3, measured relative errors 2.8e-6 (K), 3.7e-8 (e), 7.2e-4 (h); at steps 1e-5 and 1e-4 the
    K differences carry the step-size controller's noise (3.7e-3, 8.8e-4).

    Autodiff holds the step sizes: it is the exact derivative of the run with its steps frozen
    (differences of that run at step 1e-6 agree to 2e-7), and a change of the drop height moves
    the contact onset inside a frozen step, an error that rtol does not control. dy/dh against
    the converged slope: 2.4e-3 at rtol 1e-10, 1.3e-3 at 1e-11, 7.2e-4 at 1e-12, 3.8e-4 at 1e-13."""
    ad, fd = gradients(1e-3, dt=0.1, solver=jaxmbd.Adaptive(diffrax.Kvaerno5(), rtol=1e-12, atol=1e-12, max_steps=20000))
    np.testing.assert_allclose(ad, fd, rtol=2e-3)
    np.testing.assert_allclose(ad, TRUE_GRADIENT, rtol=2e-3)


# model file and validation ----------------------------------------------------------------------
def contact_zoo():
    b = jaxmbd.ModelBuilder()
    b.body("femur", 8.0, 0.1, q=(0.0, 0.5, -1.5)).body("tibia", 3.0, 0.05, q=(0.0, 0.1, -1.5))
    b.spring_damper(("femur", "tibia"), ((0.0, 0.0), (0.0, 0.0)), k=10.0, l0=0.4)
    b.ground_contact("tibia", (0.02, -0.2), 0.03, 2e5, law="flores", damping=0.6, mu=0.8, smoothing=0.05,
                     friction="viscous", ground_height=0.01, ground_angle=0.05, approach_velocity=0.7, name="heel")
    b.circle_contact(("femur", "tibia"), ((0.0, -0.2), (0.0, 0.2)), (0.025, 0.3), 1e6, exponent=1.2, name="knee")
    return b.build()


def test_model_file_round_trip():
    model = contact_zoo()
    text = jaxmbd.dump_model(model)
    assert text.count("[[contact]]") == 2
    again = jaxmbd.loads_model(text)
    assert jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(model)
    for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(model)):
        np.testing.assert_array_equal(a, b)
    assert jaxmbd.dump_model(again) == text
    heel = again.forces[1]
    assert (heel.law, heel.friction, float(heel.damping), float(heel.ground_angle)) == ("flores", "viscous", 0.6, 0.05)


@pytest.mark.parametrize("change, message", [
    (dict(radius=-0.1), "contact 'c': radius must be non-negative"),
    (dict(stiffness=-1.0), "contact 'c': stiffness must be positive"),
    (dict(law="kelvin"), "contact 'c': unknown law 'kelvin'"),
    (dict(law="flores", damping=1.2), r"contact 'c': the coefficient of restitution \(damping\) must lie in \(0, 1\]"),
    (dict(law="lankarani-nikravesh", damping=0.0), "must lie in"),
    (dict(friction="coulomb"), "contact 'c': unknown friction 'coulomb'"),
    (dict(body="ground"), "contact 'c': the ground cannot touch itself"),
])
def test_builder_validation(change, message):
    b = jaxmbd.ModelBuilder().body("foot", 1.0, 0.01, q=(0.0, 0.0, 0.0))
    kwargs = dict(body="foot", point=(0.0, 0.0), radius=0.02, stiffness=1e5, name="c") | change
    with pytest.raises(jaxmbd.ModelError, match=message):
        b.ground_contact(**kwargs)


def test_model_file_contact_errors():
    text = jaxmbd.dump_model(contact_zoo()).replace('law = "flores"', 'law = "spring"')
    with pytest.raises(jaxmbd.ModelError, match=r"contact\[0\] \('heel'\): law: expected one of"):
        jaxmbd.loads_model(text)


def test_sliding_disc_ends_rolling(ground):
    """Angular momentum about the contact point is conserved (friction and normal force act
    there), so the disc ends rolling at v = v0 rho^2 / (rho^2 + J/m), rho = R - d its lever arm,
    with phidot = -v / rho; reached at t = v0 J / (mu g (m rho^2 + J)) (closed forms)."""
    _, sol = ground
    rho, j = R - D_REST, 0.5 * R**2  # per unit mass
    v_roll = V_SLIDE * rho**2 / (rho**2 + j)
    assert float(sol.qd[-1, 4, 0]) == pytest.approx(v_roll, rel=1e-6)
    assert float(sol.qd[-1, 4, 2]) == pytest.approx(-v_roll / rho, rel=1e-6)
    slip = np.asarray(sol.qd[:, 4, 0] + sol.qd[:, 4, 2] * rho)
    t_roll = V_SLIDE * j / (MU * G * (rho**2 + j))
    t_measured = float(sol.t[np.argmax(slip < V_S)])
    assert t_measured == pytest.approx(t_roll, abs=V_S / (MU * G) + DT_GROUND * SAVE_GROUND)
