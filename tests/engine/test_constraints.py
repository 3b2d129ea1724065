"""Every constraint family against autodiff of its own residual.

For random states (q, qd, t) the analytic terms returned by each family are checked against
independent definitions computed from Phi alone:

- Phi_q   = jax.jacfwd(Phi, q)
- Phi_t   = d Phi / d t by autodiff
- gamma   = -(d/dt)(Phi_q qd + Phi_t) at qdd = 0, i.e. minus the directional derivative of the
            velocity-level expression v(q, t) = Phi_q qd + Phi_t along (q, t) with tangent
            (qd, 1), via jax.jvp; v itself is the jvp of Phi along the same tangent (so no
            analytic Jacobian enters the reference).

Checked both on the family's `terms` (blocks jac_i, jac_j, batch rows independent) and through
`jaxmbd.constraint_system` on a small ModelBuilder model (dense Jacobian over all q).
"""

import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd

# Analytic and autodiff expressions differ only by float64 rounding of O(1..10) quantities.
RTOL = 1e-12
ATOL = 1e-12
NSTATES = 3  # random states per case

BODIES = (("a", 1.2, 0.07), ("b", 0.8, 0.03))


def _functions():
    knots = np.array([0.0, 0.3, 0.45, 0.9, 1.2, 1.6])
    return {
        "linear": lambda i: jaxmbd.Linear(value=0.4 + 0.1 * i, rate=-0.7 + 0.3 * i),
        "sine": lambda i: jaxmbd.Sine(amplitude=0.5 + 0.2 * i, omega=2.3 + i, phase=0.3 - i, offset=0.6),
        "spline": lambda i: jaxmbd.Spline(knots, 0.5 + 0.3 * np.sin(2.1 * knots + i) + 0.1 * knots**2),
    }


def _builder(rng):
    b = jaxmbd.ModelBuilder()
    for name, m, j in BODIES:
        b.body(name, m, j, rng.normal(size=3))
    return b


def _pt(rng):
    return rng.normal(scale=0.5, size=2)


def _pts(rng):
    return (_pt(rng), _pt(rng))


def joint_case(family, rng):
    """A builder with two constraints of `family` (a batch of two), one of them to the ground."""
    b = _builder(rng)
    if family == "revolute":
        b.revolute(("ground", "a"), _pts(rng)).revolute(("a", "b"), _pts(rng))
    elif family == "translational":
        b.translational(("a", "b"), _pts(rng), axis=rng.normal(size=2), angle=0.3)
        b.translational(("ground", "a"), _pts(rng), axis=rng.normal(size=2) * 3.0, angle=-1.1)
    elif family == "rigid":
        b.rigid(("a", "b"), _pts(rng), angle=0.7).rigid(("b", "ground"), _pts(rng), angle=-0.2)
    elif family == "absolute":
        b.absolute("a", fix=("x", "phi"), values=(0.3, 0.1)).absolute("b", fix=("y",), values=(-0.2,))
    elif family == "relative_angle":
        b.relative_angle(("a", "b"), 0.4).relative_angle(("ground", "b"), -0.9)
    elif family == "distance":
        b.distance(("a", "b"), _pts(rng), 0.8).distance(("ground", "a"), _pts(rng), 1.3)
    return b


def driver_case(family, fkind, rng):
    """A builder with two drivers of `family` using the function kind `fkind`."""
    b = _builder(rng)
    fn = _functions()[fkind]
    if family == "angle_driver":
        b.angle_driver("a", fn(0)).angle_driver("b", fn(1))
    elif family == "relative_angle_driver":
        b.relative_angle_driver(("a", "b"), fn(0)).relative_angle_driver(("ground", "b"), fn(1))
    elif family == "coordinate_driver":
        b.coordinate_driver("a", "x", fn(0), point=_pt(rng)).coordinate_driver("b", "y", fn(1), point=_pt(rng))
    elif family == "distance_driver":
        b.distance_driver(("a", "b"), _pts(rng), fn(0)).distance_driver(("b", "ground"), _pts(rng), fn(1))
    elif family == "relative_coordinate_driver":
        b.relative_coordinate_driver(("a", "b"), "x", fn(0), points=_pts(rng))
        b.relative_coordinate_driver(("ground", "a"), "y", fn(1), points=_pts(rng))
    elif family == "point_offset_driver":
        b.point_offset_driver(("a", "b"), _pts(rng), rng.normal(size=2), fn(0))
        b.point_offset_driver(("ground", "a"), _pts(rng), rng.normal(size=2) * 0.2, fn(1))
    return b


JOINTS = ["revolute", "translational", "rigid", "absolute", "relative_angle", "distance"]
DRIVERS = [
    "angle_driver", "relative_angle_driver", "coordinate_driver", "relative_coordinate_driver", "distance_driver",
    "point_offset_driver",
]  # fmt: skip
CASES = [(f, None) for f in JOINTS] + [(f, k) for f in DRIVERS for k in ("linear", "sine", "spline")]
FAMILY_CLASS = {
    "revolute": "Revolute", "translational": "Translational", "rigid": "Rigid", "absolute": "Absolute",
    "relative_angle": "RelativeAngle", "distance": "Distance", "angle_driver": "AngleDriver",
    "relative_angle_driver": "RelativeAngleDriver", "coordinate_driver": "CoordinateDriver",
    "distance_driver": "DistanceDriver", "point_offset_driver": "PointOffsetDriver",
    "relative_coordinate_driver": "RelativeCoordinateDriver",
}


def build(family, fkind, seed):
    rng = np.random.default_rng(seed)
    b = joint_case(family, rng) if fkind is None else driver_case(family, fkind, rng)
    # prepared as every analysis does (spline knot curvatures solved once, not in each trace)
    return b.build().prepared(), rng


def _states(rng, shape):
    for _ in range(NSTATES):
        q = rng.normal(size=shape)
        q[..., 2] = rng.uniform(-np.pi, np.pi, size=shape[:-1])
        yield jnp.asarray(q), jnp.asarray(rng.normal(scale=1.5, size=shape)), jnp.asarray(rng.uniform(0.05, 1.5))


def _close(actual, expected, what):
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), rtol=RTOL, atol=ATOL, err_msg=what)


@pytest.mark.parametrize("family,fkind", CASES, ids=[f if k is None else f"{f}-{k}" for f, k in CASES])
def test_family_terms(family, fkind):
    """`terms` of the (single, batched) family against autodiff, bodies i and j both random."""
    model, rng = build(family, fkind, seed=zlib.crc32(f"{family}-{fkind}".encode()))
    families = model.constraint_families
    assert len(families) == 1, "the builder must batch constraints of one family"
    fam = families[0]
    assert type(fam).__name__ == FAMILY_CLASS[family]
    k = len(fam)
    assert k == (3 if family == "absolute" else 2)
    rows = np.arange(k)

    @jax.jit
    def check(qi, qdi, qj, qdj, t):
        terms = fam.terms(qi, qdi, qj, qdj, t)
        phi = lambda a, b, s: fam.terms(a, qdi, b, qdj, s).phi
        ji_full = jax.jacfwd(phi, 0)(qi, qj, t)  # (k, nc, k, 3)
        jj_full = jax.jacfwd(phi, 1)(qi, qj, t)
        phi_t = jax.jacfwd(phi, 2)(qi, qj, t)

        def velocity(a, b, s):
            return jax.jvp(lambda x, y, z: phi(x, y, z), (a, b, s), (qdi, qdj, jnp.ones_like(s)))[1]

        _, dv = jax.jvp(velocity, (qi, qj, t), (qdi, qdj, jnp.ones_like(t)))
        phi_other_qd = fam.terms(qi, 2.0 * qdi + 1.0, qj, -qdj, t).phi
        return terms, ji_full, jj_full, phi_t, -dv, phi_other_qd

    for qi, qdi, t in _states(rng, (k, 3)):
        qj, qdj = jnp.asarray(rng.normal(size=(k, 3))), jnp.asarray(rng.normal(size=(k, 3)))
        terms, ji_full, jj_full, phi_t, gamma, phi_other_qd = check(qi, qdi, qj, qdj, t)
        nc = fam.nequations
        assert terms.phi.shape == (k, nc) and terms.jac_i.shape == (k, nc, 3) and terms.gamma.shape == (k, nc)
        _close(phi_other_qd, terms.phi, "phi must not depend on the velocities")
        _close(terms.jac_i, ji_full[rows, :, rows], "jac_i")
        _close(terms.jac_j, jj_full[rows, :, rows], "jac_j")
        # rows of a batch are independent: no cross-derivatives between members
        off = ~np.eye(k, dtype=bool)
        _close(np.asarray(ji_full).transpose(0, 2, 1, 3)[off], 0.0, "cross-member jac_i")
        _close(np.asarray(jj_full).transpose(0, 2, 1, 3)[off], 0.0, "cross-member jac_j")
        _close(terms.phi_t, phi_t, "phi_t")
        _close(terms.gamma, gamma, "gamma")


@pytest.mark.parametrize("family,fkind", CASES, ids=[f if k is None else f"{f}-{k}" for f, k in CASES])
def test_constraint_system(family, fkind):
    """`constraint_system` of a ModelBuilder model: dense Phi_q, Phi_t and gamma over all q."""
    model, rng = build(family, fkind, seed=1 + zlib.crc32(f"{family}-{fkind}".encode()))
    n, m = model.nbody, model.nconstraints

    @jax.jit
    def check(q, qd, t):
        sys = jaxmbd.constraint_system(model, q, qd, t)
        phi = lambda a, s: jaxmbd.constraint_system(model, a, jnp.zeros_like(a), s).phi
        jac = lambda a, s: jax.jacfwd(phi, 0)(a, s).reshape(m, 3 * n)
        velocity = lambda a, s: jax.jvp(phi, (a, s), (qd, jnp.ones_like(s)))[1]
        _, dv = jax.jvp(velocity, (q, t), (qd, jnp.ones_like(t)))
        return sys, phi(q, t), jac(q, t), jax.jacfwd(phi, 1)(q, t), -dv

    for q, qd, t in _states(rng, (n, 3)):
        sys, phi, jac, phi_t, gamma = check(q, qd, t)
        assert sys.phi.shape == (m,) and sys.jac.shape == (m, 3 * n)
        _close(sys.phi, phi, "phi")
        _close(sys.jac, jac, "jac")
        _close(sys.phi_t, phi_t, "phi_t")
        _close(sys.gamma, gamma, "gamma")


def test_mixed_model_row_layout():
    """A model mixing all joint families and every driver: rows are joints then drivers, and the
    assembled system still matches autodiff (the one-hot scatter of blocks into columns)."""
    rng = np.random.default_rng(7)
    b = jaxmbd.ModelBuilder()
    for name in "abcd":
        b.body(name, 1.0, 0.1, rng.normal(size=3))
    b.revolute(("ground", "a"), _pts(rng), name="r1").translational(("a", "b"), _pts(rng), axis=(1.0, 0.5), name="t1")
    b.distance(("b", "c"), _pts(rng), 0.7, name="d1").rigid(("c", "d"), _pts(rng), name="w1")
    b.angle_driver("a", jaxmbd.Sine(0.3, 2.0), name="m1").revolute(("d", "b"), _pts(rng), name="r2")
    b.point_offset_driver(("a", "d"), _pts(rng), (0.0, 1.0), jaxmbd.Linear(0.1, 0.2), name="p1")
    model = b.build()
    names = model.row_names()
    assert names[:6] == ["r1", "r1", "r2", "r2", "t1", "t1"]
    assert names[-3:] == ["m1", "p1", "p1"]
    q, qd, t = next(_states(rng, (4, 3)))
    m = len(names)

    @jax.jit
    def check(q, qd, t):
        sys = jaxmbd.constraint_system(model, q, qd, t)
        phi = lambda a, s: jaxmbd.constraint_system(model, a, jnp.zeros_like(a), s).phi
        velocity = lambda a, s: jax.jvp(phi, (a, s), (qd, jnp.ones_like(s)))[1]
        return sys, jax.jacfwd(phi)(q, t).reshape(m, 12), -jax.jvp(velocity, (q, t), (qd, jnp.ones_like(t)))[1]

    sys, jac, gamma = check(q, qd, t)
    _close(sys.jac, jac, "jac")
    _close(sys.gamma, gamma, "gamma")
