"""The fitting toolkit: parameter paths and transforms, Levenberg-Marquardt and optax against
closed-form least squares, standard errors against the textbook formula, identifiability,
divergence, checkpoints and resume."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd import ModelError
from jaxmbd.fitting import Parameter, ParameterSet, least_squares, minimize
from jaxmbd.fitting.params import physical_slope, to_physical, to_unconstrained


def _line_data(seed=0, n=40):
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 2.0, n)
    y = 1.5 + 0.7 * x + 0.05 * rng.normal(size=n)
    return x, y


def _line_params():
    model = jaxmbd.models.spring_pendulum(k=1.0, c=1.0)
    return ParameterSet(model, [Parameter("forces.spring.k"), Parameter("forces.spring.c")])


@pytest.mark.parametrize("transform", ["identity", "log", "softplus", ("box", -1.0, 3.0)])
def test_transforms_round_trip(transform):
    values = np.array([0.3, 1.0, 2.5])
    z = to_unconstrained(transform, values, "p")
    np.testing.assert_allclose(to_physical(transform, jnp.asarray(z)), values, rtol=1e-12)


@pytest.mark.parametrize("transform", ["identity", "log", "softplus", ("box", -1.0, 3.0)])
def test_physical_slopes_are_the_transforms_derivatives(transform):
    """`physical_slope` (NumPy) against forward-mode autodiff of `to_physical`, and in the tails
    (where 1 - sigmoid cancels) against the tails' closed forms e^-|z| / (1 + e^-|z|)^k."""
    z = np.array([-4.0, -0.2, 0.0, 0.7, 4.0])
    autodiff = np.diagonal(jax.jacfwd(lambda u: to_physical(transform, u))(jnp.asarray(z)))
    np.testing.assert_allclose(physical_slope(transform, z), autodiff, rtol=1e-13)
    tail = np.exp(-30.0)
    expected = {"identity": [1.0, 1.0], "log": [np.exp(-30.0), np.exp(30.0)], "softplus": [tail / (1 + tail), 1 / (1 + tail)]}
    expected = expected.get(transform, [4.0 * tail / (1 + tail) ** 2] * 2)
    np.testing.assert_allclose(physical_slope(transform, np.array([-30.0, 30.0])), expected, rtol=1e-14)


def test_paths_set_the_named_leaves_only():
    model = jaxmbd.models.four_bar()
    params = ParameterSet(
        model,
        [
            Parameter("bodies.coupler.mass", transform="log", initial=2.5),
            Parameter("joints.B.points_i[1]", initial=0.01),
            Parameter("drivers.motor.function.rate", initial=3.0),
        ],
    )
    assert params.names == ("bodies.coupler.mass", "joints.B.points_i[1]", "drivers.motor.function.rate")
    fitted = params.apply(None, params.z0)
    assert float(fitted.mass[1]) == pytest.approx(2.5)
    np.testing.assert_array_equal(np.asarray(fitted.mass)[[0, 2]], np.asarray(model.mass)[[0, 2]])
    family = [g for g in fitted.joints if "B" in g.names][0]
    row = list(family.names).index("B")
    assert float(family.points_i[row, 1]) == pytest.approx(0.01)
    assert float(family.points_i[row, 0]) == float([g for g in model.joints if "B" in g.names][0].points_i[row, 0])
    assert float(fitted.drivers[0].function.rate[0]) == pytest.approx(3.0)
    assert jax.tree.structure(fitted) == jax.tree.structure(model)


def _four_bar_set(mass, lo, hi, prior):
    model = jaxmbd.models.four_bar(crank=0.08 + 0.01 * mass)  # base models that differ
    return ParameterSet(model, [Parameter("bodies.coupler.mass", "log", mass, "kg", prior=prior),
                                Parameter("joints.B.points_i[1]", ("box", lo, hi), 0.5 * (lo + hi))])  # fmt: skip


def test_sets_of_one_structure_share_a_program():
    """A set whose base model, boxes and priors are another's `constants()` maps every z as that
    other set does: one program compiled from the first serves both (traced once); sets that
    differ in a parameter's kind or label have another structure."""
    a, b = _four_bar_set(2.0, -0.1, 0.1, (2.0, 0.5)), _four_bar_set(3.0, 0.0, 0.3, (2.5, 0.2))
    assert a.structure() == b.structure()
    traces = []

    @jax.jit
    def mapped(z, constants):
        traces.append(1)
        p = a.with_constants(constants)
        return p.apply(None, z), p.prior_residuals(z), jnp.stack(list(p.values(z).values()))

    z = jnp.asarray([0.7, -1.3])
    for s in (a, b):
        model, prior, values = mapped(z, s.constants())
        assert jax.tree.all(jax.tree.map(lambda u, v: bool(jnp.array_equal(u, v)), model, s.apply(None, z)))
        np.testing.assert_array_equal(prior, s.prior_residuals(z))
        np.testing.assert_array_equal(values, jnp.stack(list(s.values(z).values())))
    assert len(traces) == 1
    other = ParameterSet(a.model, [Parameter("bodies.coupler.mass", "softplus", 2.0), a.parameters[1]])
    renamed = ParameterSet(a.model, [a.parameters[0], dataclasses.replace(a.parameters[1], name="pivot")])
    assert len({a.structure(), other.structure(), renamed.structure()}) == 3


def test_centre_of_mass_shift_keeps_the_mechanism():
    """Moving a body's centre of mass must leave every joint closed and the initial motion
    consistent: Phi(q0) = 0 and Phi_q qd0 + Phi_t = 0 still hold (the four-bar is driven)."""
    model = jaxmbd.models.four_bar()
    q, qd, _ = jaxmbd.assemble(model)
    model = model.replace(q0=q, qd0=jaxmbd.solve_velocity(model, q, 0.0))
    params = ParameterSet(model, [Parameter("bodies.coupler.com", initial=(0.05, -0.02))])
    moved = params.apply(None, params.z0)
    system = jaxmbd.constraint_system(moved, moved.q0, moved.qd0, 0.0)
    assert float(jnp.max(jnp.abs(system.phi))) < 1e-14
    assert float(jnp.max(jnp.abs(system.jac @ moved.qd0.reshape(-1) + system.phi_t))) < 1e-13
    assert float(jnp.linalg.norm(moved.q0[1, :2] - model.q0[1, :2])) == pytest.approx(np.hypot(0.05, 0.02))


def test_total_mass_is_held():
    model = jaxmbd.models.double_pendulum(m1=2.0, m2=1.0)
    params = ParameterSet(model, [Parameter("bodies.rod2.mass", transform="log", initial=2.0)], total_mass=3.0)
    fitted = params.apply(None, params.z0)
    assert float(jnp.sum(fitted.mass)) == pytest.approx(3.0)
    assert float(fitted.mass[0]) == pytest.approx(2.0)


@pytest.mark.parametrize(
    "parameter, message",
    [
        (Parameter("bodies.femur.mass"), "no body named 'femur'"),
        (Parameter("bodies.rod.volume"), "mass, inertia and com"),
        (Parameter("forces.spring.stiffness"), "no such field"),
        (Parameter("joints.elbow.points_i"), "no joint named 'elbow'"),
        (Parameter("mass"), "not understood"),
        (Parameter("forces.spring.k", transform="log", initial=-1.0), "positive start value"),
        (Parameter("forces.spring.k", transform=("box", 0.0, 1.0), initial=5.0), "not inside its box"),
    ],
)
def test_bad_parameters_are_named(parameter, message):
    with pytest.raises(ModelError, match=message):
        ParameterSet(jaxmbd.models.spring_pendulum(), [parameter])


def test_unknown_transform_is_a_configuration_error():
    with pytest.raises(jaxmbd.ConfigurationError, match="unknown transform"):
        ParameterSet(jaxmbd.models.spring_pendulum(), [Parameter("forces.spring.k", transform="cube")])


def test_least_squares_matches_closed_form_with_textbook_errors():
    """A straight-line fit y = a + b x through the parameter set: the LM optimum equals the
    normal-equation solution and the standard errors equal s^2 (X^T X)^-1."""
    x, y = _line_data()
    params = _line_params()
    residuals = lambda z: (lambda v: v[0] + v[1] * x - y)(jnp.stack(list(params.values(z).values())))
    result = least_squares(residuals, params, progress=False)
    X = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    s2 = r @ r / (len(x) - 2)
    se = np.sqrt(np.diag(s2 * np.linalg.inv(X.T @ X)))
    assert result.status == "converged"
    np.testing.assert_allclose(list(result.values.values()), coef, rtol=1e-9)
    np.testing.assert_allclose(list(result.stderr.values()), se, rtol=1e-6)
    corr = s2 * np.linalg.inv(X.T @ X)
    assert result.correlation[0][1] == pytest.approx(corr[0, 1] / np.sqrt(corr[0, 0] * corr[1, 1]), rel=1e-6)
    assert result.identifiability == ()


def test_grouped_standard_errors_are_the_spread_of_the_estimate():
    """Two signals of one line y = a + b x, 0.05 and 2.0 of noise, fitted with unit weights (the
    rows in their units): over 4000 noise draws the estimates' spread is the grouped sandwich
    error (each signal with its own variance) to Monte Carlo accuracy (measured within 2.5 %),
    while one pooled s^2 is 36 % off; with the noisy signal's rows weighted by 100 (another
    unit) the estimate's spread changes, the grouped errors follow it and the pooled ones are
    55 % off."""
    from jaxmbd.fitting.uncertainty import uncertainty

    rng = np.random.default_rng(3)
    x1, x2 = np.linspace(0.0, 1.0, 30), np.linspace(0.0, 2.0, 10)
    X = np.vstack([np.column_stack([np.ones_like(x1), x1]), np.column_stack([np.ones_like(x2), x2])])
    sd = np.r_[np.full(30, 0.05), np.full(10, 2.0)]
    groups = [np.arange(30), np.arange(30, 40)]
    for weight in (1.0, 100.0):
        w = np.r_[np.ones(30), np.full(10, weight)]
        Xw = X * w[:, None]
        draws = X @ [1.5, 0.7] + sd[None, :] * rng.normal(size=(4000, 40))
        coef = np.linalg.lstsq(Xw, (draws * w[None, :]).T, rcond=None)[0].T  # (4000, 2)
        spread = coef.std(axis=0)
        grouped, pooled = [], []
        for y in draws[:200]:
            c = np.linalg.lstsq(Xw, y * w, rcond=None)[0]
            r = (Xw @ c - y * w)
            grouped.append(uncertainty(Xw, r, c, ["a", "b"], groups=groups).stderr)
            pooled.append(uncertainty(Xw, r, c, ["a", "b"]).stderr)
        np.testing.assert_allclose(np.sqrt(np.mean(np.square(grouped), axis=0)), spread, rtol=0.08)
        assert np.max(np.abs(np.sqrt(np.mean(np.square(pooled), axis=0)) / spread - 1)) > 0.3  # measured 0.36, 0.55


def test_groups_must_partition_the_rows():
    from jaxmbd.fitting.uncertainty import uncertainty

    with pytest.raises(ValueError, match="each of the 4 residual rows once"):
        uncertainty(np.eye(4)[:, :2], np.ones(4), [1.0, 1.0], ["a", "b"], groups=[[0, 1], [1, 2, 3]])


@pytest.mark.parametrize("log_b0", [0.0, -800.0])  # b from 1, or from exp(-800) = 0 exactly (underflowed)
def test_parameter_at_its_bound_keeps_its_sensitivity(log_b0):
    """A falling line y = a + b x fitted with b > 0 (log): b ends at 0, a at the mean of y, and
    the standard errors are the textbook ones of both columns at that point (not those of a
    alone, with b taken as known); the report says b is at its bound."""
    x, y = _line_data()
    y = y - 1.0 * x  # slope -0.3
    model = jaxmbd.models.spring_pendulum(k=1.0, c=1.0)
    params = ParameterSet(model, [Parameter("forces.spring.k"), Parameter("forces.spring.c", transform="log")])
    residuals = lambda z: (lambda v: v[0] + v[1] * x - y)(jnp.stack(list(params.values(z).values())))
    result = least_squares(residuals, params, z0=jnp.asarray([1.0, log_b0]), progress=False)
    assert result.values["forces.spring.c"] < 1e-12
    assert result.values["forces.spring.k"] == pytest.approx(np.mean(y), rel=1e-9)
    X = np.column_stack([np.ones_like(x), x])
    r = y - np.mean(y)
    se = np.sqrt(np.diag(r @ r / (len(x) - 2) * np.linalg.inv(X.T @ X)))
    np.testing.assert_allclose(list(result.stderr.values()), se, rtol=1e-6)
    assert any(w.startswith("forces.spring.c ended at 0, a bound of its transform") for w in result.identifiability), result.identifiability


@pytest.mark.parametrize("optimizer", ["adam", "lbfgs"])
def test_optax_reaches_the_same_optimum(optimizer):
    x, y = _line_data()
    params = _line_params()
    residuals = lambda z: (lambda v: v[0] + v[1] * x - y)(jnp.stack(list(params.values(z).values())))
    loss = lambda z: 0.5 * jnp.sum(residuals(z) ** 2)
    steps, lr = (3000, 0.05) if optimizer == "adam" else (100, 1.0)
    result = minimize(loss, params, optimizer=optimizer, steps=steps, learning_rate=lr, residuals=residuals, progress=False)
    coef = np.linalg.lstsq(np.column_stack([np.ones_like(x), x]), y, rcond=None)[0]
    np.testing.assert_allclose(list(result.values.values()), coef, rtol=1e-4 if optimizer == "adam" else 1e-8)
    assert np.all(np.isfinite(list(result.stderr.values())))


def test_identifiability_names_the_combination():
    """y = a b x: only the product is determined; the report must name a and b."""
    x, y = _line_data()
    params = _line_params()
    residuals = lambda z: (lambda v: v[0] * v[1] * x - y)(jnp.stack(list(params.values(z).values())))
    result = least_squares(residuals, params, progress=False)
    assert any("forces.spring.k" in w and "forces.spring.c" in w for w in result.identifiability), result.identifiability


def test_weak_combination_is_named_with_one_sign():
    """A weak direction is named the same whichever sign the SVD gives it: largest term positive."""
    from jaxmbd.fitting.uncertainty import _combination

    direction = np.array([0.3, -0.8, 0.05, 0.52])
    names = ["a", "b", "c", "d"]
    assert _combination(direction, names) == _combination(-direction, names) == "+0.80 b -0.52 d -0.30 a"


def test_divergence_keeps_the_best_point():
    params = _line_params()

    def loss(z):
        v = jnp.stack(list(params.values(z).values()))
        # finite near the start, NaN once the first parameter passes 3
        return jnp.where(v[0] < 3.0, jnp.sum((v - 10.0) ** 2), jnp.nan)

    result = minimize(loss, params, optimizer="adam", steps=500, learning_rate=0.5, progress=False)
    assert result.status == "diverged" and "kept the best point" in result.message
    assert np.isfinite(result.loss) and result.values["forces.spring.k"] < 3.0


def test_nan_start_is_reported():
    params = _line_params()
    result = least_squares(lambda z: jnp.full(3, jnp.nan), params, progress=False)
    assert result.status == "diverged" and "not finite" in result.message


def test_checkpoint_and_resume(tmp_path):
    x, y = _line_data()
    params = _line_params()
    residuals = lambda z: (lambda v: jnp.exp(v[0] * 0.3) + v[1] * x - y)(jnp.stack(list(params.values(z).values())))
    full = least_squares(residuals, params, progress=False)
    partial = least_squares(residuals, params, max_iter=2, out=tmp_path, progress=False)
    assert partial.status == "max_iter"
    saved = json.loads((tmp_path / "checkpoint.json").read_text())
    assert len(saved["payload"]["history"]) == 2
    resumed = least_squares(residuals, params, out=tmp_path, resume=True, progress=False)
    assert resumed.status == "converged"
    np.testing.assert_allclose(list(resumed.values.values()), list(full.values.values()), rtol=1e-8)
    with pytest.raises(ValueError, match="checkpoint is of another fit"):
        other = ParameterSet(params.model, [Parameter("forces.spring.k")])
        least_squares(lambda z: z, other, out=tmp_path, resume=True, progress=False)


def test_result_files(tmp_path):
    x, y = _line_data()
    params = _line_params()
    residuals = lambda z: (lambda v: v[0] + v[1] * x - y)(jnp.stack(list(params.values(z).values())))
    result = least_squares(residuals, params, progress=False)
    result.write(tmp_path)
    for name in ("fit_result.json", "parameters.csv", "history.csv", "loss.png", "correlation.png"):
        assert (tmp_path / name).is_file(), name
    data = json.loads((tmp_path / "fit_result.json").read_text())
    assert [p["name"] for p in data["parameters"]] == list(params.names)
    assert "parameter" in result.table() and "std. error" in result.table()


def test_loss_terms():
    from jaxmbd.fitting import losses

    # a marker 0.1 m along the body x axis of a body at (1, 2) rotated by 90 deg is at (1, 2.1)
    q = jnp.array([[[1.0, 2.0, np.pi / 2]]])
    np.testing.assert_allclose(losses.marker_positions(q, [0], [[0.1, 0.0]]), [[[1.0, 2.1]]], atol=1e-15)
    measured = jnp.array([[[1.0, 2.11]], [[np.nan, np.nan]]])
    r = losses.marker_tracking(jnp.concatenate([q, q]), [0], [[0.1, 0.0]], measured, scale_m=0.01)
    np.testing.assert_allclose(r, [0.0, -1.0, 0.0, 0.0], atol=1e-12)  # 1 cm = 1 unit; missing left out
    bw = 700.0
    np.testing.assert_allclose(losses.grf_tracking(jnp.array([707.0]), jnp.array([700.0]), bw), [1.0])
    np.testing.assert_allclose(losses.angle_tracking(jnp.deg2rad(jnp.array([2.0, 1.0])), jnp.zeros(2), mask=[True, False]), [2.0, 0.0])
    mask = losses.phase_mask(np.array([0.0, 0.1, 0.2, 0.3, 0.4]), 0.1, 0.3)
    assert mask.tolist() == [False, True, True, True, False]
    drv = jnp.array([[3.0, 4.0], [0.0, -2.0]])
    np.testing.assert_allclose(losses.driver_reaction_residuals(drv, ["b"], ["a", "b"], scale=2.0), [2.0, -1.0])
    assert float(losses.sum_of_squares(jnp.array([3.0]), jnp.array([4.0]))) == pytest.approx(12.5)
