"""One parameter vector over several models (`params.concatenated`), a Levenberg-Marquardt fit
with a Jacobian given by blocks, and the joint knee-swing and foot-contact fit
(`jaxmbd.fitting.problems.joint_gait`, `jaxmbd fit --problem joint`)."""

import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd import ModelError
from jaxmbd.fitting import Parameter, ParameterSet, least_squares
from jaxmbd.fitting.params import concatenated
from jaxmbd.fitting.problems import joint_gait

from helpers.interrupt import run_interrupted


def _two_sets():
    pendulum = jaxmbd.models.spring_pendulum(k=2.0, c=0.5)
    double = jaxmbd.models.double_pendulum()
    a = ParameterSet(pendulum, [Parameter("forces.spring.k", "log", unit="N/m", prior=(2.5, 0.5)), Parameter("forces.spring.c")])
    b = ParameterSet(double, [Parameter("bodies.rod1.mass", "log", prior=(1.0, 0.2)), Parameter("bodies.rod2.com", initial=(0.01, -0.02))])
    return a, b


def test_concatenated_set_applies_each_part_to_its_own_model():
    a, b = _two_sets()
    joint = concatenated(a, b)
    np.testing.assert_allclose(joint.z0, np.concatenate([a.z0, b.z0]), rtol=1e-14)
    assert joint.names == a.names + b.names and joint.units == a.units + b.units
    z = jnp.asarray([0.3, 0.1, -0.2, 0.04, 0.03])
    got = joint.apply(None, z)
    want = (a.apply(None, z[:2]), b.apply(None, z[2:]))
    for g, w in zip(got, want):
        for x, y in zip(jax.tree.leaves(g), jax.tree.leaves(w)):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(joint.prior_residuals(z), np.concatenate([a.prior_residuals(z[:2]), b.prior_residuals(z[2:])]))
    assert joint.values(z) == {**a.values(z[:2]), **b.values(z[2:])}


def test_concatenated_set_refuses_what_it_would_lose():
    a, _ = _two_sets()
    with pytest.raises(ModelError, match="given twice"):
        concatenated(a, a)
    heavy = ParameterSet(jaxmbd.models.double_pendulum(), [Parameter("bodies.rod1.mass", "log")], total_mass=3.0)
    with pytest.raises(ModelError, match="total_mass"):
        concatenated(a, heavy)


def test_least_squares_with_a_given_jacobian_reaches_the_closed_form():
    """Two independent straight-line fits in one vector, the Jacobian given by blocks: the
    optimum is each line's normal-equation solution, with the standard errors of each."""
    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 2.0, 30)
    y1, y2 = 1.5 + 0.7 * x + 0.05 * rng.normal(size=30), -0.4 + 2.0 * x + 0.05 * rng.normal(size=30)
    pendulum = jaxmbd.models.spring_pendulum(k=1.0, c=1.0)
    first = ParameterSet(pendulum, [Parameter("forces.spring.k", name="a1"), Parameter("forces.spring.c", name="b1")])
    second = ParameterSet(pendulum, [Parameter("forces.spring.k", name="a2"), Parameter("forces.spring.c", name="b2")])
    joint = concatenated(first, second)
    X = np.column_stack([np.ones_like(x), x])
    residuals = lambda z: jnp.concatenate([X @ z[:2] - y1, X @ z[2:] - y2])
    blocks = lambda z: jnp.block([[X, np.zeros_like(X)], [np.zeros_like(X), X]])
    result = least_squares(residuals, joint, jacobian=blocks, progress=False)
    for zs, y in ((slice(0, 2), y1), (slice(2, 4), y2)):
        coef = np.linalg.lstsq(X, y, rcond=None)[0]
        np.testing.assert_allclose(np.asarray(result.z)[zs], coef, rtol=1e-9)
    forward = least_squares(residuals, joint, progress=False)
    np.testing.assert_allclose(result.z, forward.z, rtol=1e-10)
    np.testing.assert_allclose(list(result.stderr.values()), list(forward.stderr.values()), rtol=1e-8)


def _two_decays():
    """Two independent exponential-decay fits y = a exp(-b t) in one vector z = [log a1, b1, log a2, b2]."""
    t = np.linspace(0.0, 3.0, 40)
    rng = np.random.default_rng(7)
    y1 = 2.0 * np.exp(-1.3 * t) + 0.01 * rng.normal(size=40)
    y2 = 0.5 * np.exp(-0.2 * t) + 0.01 * rng.normal(size=40)
    pendulum = jaxmbd.models.spring_pendulum(k=1.0, c=1.0)
    one = lambda tag: ParameterSet(pendulum, [Parameter("forces.spring.k", "log", name=f"a{tag}"), Parameter("forces.spring.c", name=f"b{tag}")])
    curve = lambda z, y: jnp.exp(z[0]) * jnp.exp(-z[1] * t) - y
    return one("1"), one("2"), (lambda z: curve(z, y1)), (lambda z: curve(z, y2))


def test_least_squares_by_blocks_takes_each_block_where_its_fit_alone_goes():
    """Independent blocks with their own damping: the joint fit's parameters, block by block,
    are those of each block fitted alone (same iterations, to rounding), and its iteration count
    is the longer of the two; one shared damping takes another path."""
    from jaxmbd.fitting.optimize import Block

    first, second, r1, r2 = _two_decays()
    start = jnp.asarray([0.0, 3.0, 2.0, 0.01])
    alone = [least_squares(r, p, z0=start[s], max_iter=200, progress=False) for r, p, s in ((r1, first, slice(0, 2)), (r2, second, slice(2, 4)))]
    residuals = lambda z: jnp.concatenate([r1(z[:2]), r2(z[2:])])
    blocks = [Block("one", range(40), [0, 1]), Block("two", range(40, 80), [2, 3])]
    joint = least_squares(residuals, concatenated(first, second), z0=start, max_iter=200, progress=False, blocks=blocks)
    np.testing.assert_allclose(joint.z, np.concatenate([a.z for a in alone]), rtol=1e-12, atol=1e-14)
    assert len(joint.history) == max(len(a.history) for a in alone) and len(alone[0].history) != len(alone[1].history)
    assert joint.status == "converged" and joint.message.startswith("one: ") and "; two: " in joint.message
    shared = least_squares(residuals, concatenated(first, second), z0=start, max_iter=200, progress=False)
    assert len(shared.history) != len(joint.history)


def test_standard_error_groups_follow_the_joint_row_layout():
    """Rows [knee (5), vertical GRF (3), AP GRF (3), swing priors (2), contact priors (4)]: the
    swing block's rows, the vertical rows with the contact priors, and the AP rows alone."""
    from jaxmbd.fitting.optimize import Block

    swing = Block("swing", [*range(5), 11, 12], range(3))
    contact = Block("contact", [*range(5, 11), *range(13, 17)], range(3, 7))
    found = joint_gait.groups(swing, contact, knee_rows=5, grf_rows=6)
    expected = [[0, 1, 2, 3, 4, 11, 12], [5, 6, 7, 13, 14, 15, 16], [8, 9, 10]]
    assert [list(map(int, g)) for g in found] == expected


def test_block_standard_errors_are_each_block_fitted_alone():
    """The second block's rows weighted by 100 (a unit change, as deg against body weights):
    each block's standard errors, correlations and identifiability are those of that block
    fitted alone, and the correlation between the blocks is zero. One pooled residual variance
    would give the first block errors 100 times too large."""
    from jaxmbd.fitting.optimize import Block

    first, second, r1, r2 = _two_decays()
    start = jnp.asarray([0.0, 3.0, 2.0, 0.01])
    alone = [least_squares(r, p, z0=start[s], max_iter=200, progress=False) for r, p, s in ((r1, first, slice(0, 2)), (r2, second, slice(2, 4)))]
    residuals = lambda z: jnp.concatenate([r1(z[:2]), 100.0 * r2(z[2:])])
    blocks = [Block("one", range(40), [0, 1]), Block("two", range(40, 80), [2, 3])]
    joint = least_squares(residuals, concatenated(first, second), z0=start, max_iter=200, progress=False, blocks=blocks)
    for a in alone:
        for name in a.names:
            np.testing.assert_allclose(joint.stderr[name], a.stderr[name], rtol=1e-6)
    corr = np.asarray(joint.correlation)
    np.testing.assert_allclose(corr[:2, :2], alone[0].correlation, atol=1e-8)
    np.testing.assert_allclose(corr[2:, 2:], alone[1].correlation, atol=1e-8)
    np.testing.assert_allclose(corr[:2, 2:], 0.0, atol=1e-9)
    assert joint.identifiability == ()


def test_least_squares_refuses_blocks_that_are_not_independent(tmp_path):
    from jaxmbd.fitting.optimize import Block

    first, second, r1, _ = _two_decays()
    residuals = lambda z: jnp.concatenate([r1(z[:2]), r1(z[2:] + z[:2])])
    joint = concatenated(first, second)
    with pytest.raises(ValueError, match="block 'two' is not independent: residual 40 depends on parameter 0"):
        least_squares(residuals, joint, progress=False, blocks=[Block("one", range(40), [0, 1]), Block("two", range(40, 80), [2, 3])])
    with pytest.raises(ValueError, match="rows must take each of the 80 rows once"):
        least_squares(residuals, joint, progress=False, blocks=[Block("one", range(40), [0, 1]), Block("two", range(39, 80), [2, 3])])


def test_least_squares_by_blocks_resumes_where_it_stopped(tmp_path):
    """A blocked fit stopped by max_iter and resumed with more iterations ends where the
    uninterrupted fit does, the block that had converged staying put."""
    from jaxmbd.fitting.optimize import Block

    first, second, r1, r2 = _two_decays()
    residuals = lambda z: jnp.concatenate([r1(z[:2]), r2(z[2:])])
    blocks = [Block("one", range(40), [0, 1]), Block("two", range(40, 80), [2, 3])]
    kwargs = dict(z0=jnp.asarray([0.0, 3.0, 2.0, 0.01]), progress=False, blocks=blocks)
    full = least_squares(residuals, concatenated(first, second), max_iter=200, **kwargs)
    cut = min(len(full.history) - 2, 8)
    part = least_squares(residuals, concatenated(first, second), max_iter=cut, out=tmp_path, **kwargs)
    assert part.status == "max_iter"
    resumed = least_squares(residuals, concatenated(first, second), max_iter=200, out=tmp_path, resume=True, **kwargs)
    np.testing.assert_array_equal(resumed.z, full.z)
    assert resumed.history == full.history and resumed.message == full.message


def test_strides_pair_each_stance_with_its_swing():
    stance = lambda hs, to: types.SimpleNamespace(heel_strike=hs, toe_off=to)
    stances = [stance(0.618, 1.409), stance(1.245, 2.017), stance(3.0, 3.5)]
    swings = [(0.165, 0.618), (1.409, 1.852), (2.017 + 0.05, 2.4)]
    pairs = joint_gait.pair(stances, swings)  # pyright: ignore[reportArgumentType]
    assert [(s.heel_strike, w) for s, w in pairs] == [(0.618, (1.409, 1.852))]
    # a stance whose following swing is missing takes the swing that ends at its heel strike
    pairs = joint_gait.pair([stance(1.245, 2.017)], [(0.788, 1.245)])  # pyright: ignore[reportArgumentType]
    assert pairs[0][1] == (0.788, 1.245)


def test_a_parameter_driven_to_infinity_is_named_not_a_crash():
    """A log parameter whose term stops acting (a contact that never touches) can run off to
    infinity; the uncertainty report names it instead of failing in its SVD."""
    from jaxmbd.fitting.uncertainty import uncertainty

    rng = np.random.default_rng(0)
    jac = np.column_stack([rng.normal(size=20), rng.normal(size=20), np.zeros(20)])
    unc = uncertainty(jac, 0.1 * rng.normal(size=20), [1.0, 2.0, np.inf], ["a", "b", "heel.stiffness"], 20, [1.0, 2.0, np.inf])
    assert np.isfinite(unc.stderr[:2]).all() and unc.stderr[2] == np.inf
    assert any(w.startswith("heel.stiffness went to inf") for w in unc.warnings)


def test_csu_strides_are_the_trials_two_gait_cycles():
    """The embedded trial's strides: each complete stance (force plate above 20 N) with the
    swing from its toe-off to the next heel strike (events of the data README)."""
    strides = joint_gait.csu_strides()
    events = [(s.stance.heel_strike, s.stance.toe_off, s.swing.time[0], s.swing.time[-1]) for s in strides]
    np.testing.assert_allclose(events, [(7.21, 7.986, 7.99, 8.40), (8.404, 9.173, 9.18, 9.59)], atol=0.011)
    for s in strides:
        assert s.stance.side == "r" and 60 < s.stance.body_weight / 9.80665 < 75


@pytest.mark.parametrize("option, message", [(["--free", "forces.knee.k"], "--free does not apply to the joint problem"),
                                             (["--side", "l"], "a CSU trial has the right leg only"),
                                             (["--model", "m.osim"], "--model applies to OpenSim trials"),
                                             (["--optimizer", "adam"], "--optimizer does not apply to the joint problem"),
                                             (["--stance", "momentum", "--delay", "0.01"], "--delay is the contact stance's")])  # fmt: skip
def test_cli_joint_refuses_options_that_do_not_apply(tmp_path, capsys, option, message):
    from jaxmbd import cli

    assert cli.main(["fit", "--problem", "joint", "--out", str(tmp_path), "--no-progress", *option]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_joint_jacobian_by_blocks_is_the_full_jacobian():
    """The Jacobian assembled from the swing and contact blocks equals forward-mode
    differentiation of the whole residual vector (so no parameter of one block acts on the
    other's rows), at a point away from the start."""
    from jaxmbd.fitting.problems import foot_contact, knee_swing_models

    train, heldout = joint_gait.csu_strides()[::-1]
    _, _, swing_params, prog, args, rows = joint_gait.swing_block(train.swing, heldout.swing, knee_swing_models.MODEL_CLASSES["passive"], None)
    foot, touch = foot_contact.foot_model(train.stance)
    contact_params = ParameterSet(foot, foot_contact.default_parameters(foot, touch))
    residuals, jacobian = joint_gait.joint_residuals(lambda zs: prog.residuals(zs, *args), rows, contact_params, train.stance)
    z = jnp.concatenate([swing_params.z0, contact_params.z0]) + 0.05 * jnp.asarray(np.random.default_rng(1).normal(size=len(swing_params) + len(contact_params)))
    np.testing.assert_allclose(jacobian(z), jax.jacfwd(residuals)(z), rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_cli_joint_fit_on_the_embedded_trial(tmp_path):
    """`jaxmbd fit --problem joint`: the report's keys, finite figures, and a fit that beats its
    baselines on the held-out stride's swing."""
    from jaxmbd import cli

    out = tmp_path / "joint"
    assert cli.main(["fit", "--problem", "joint", "--out", str(out), "--no-progress", "--max-iter", "30"]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    for tag in ("train", "heldout"):
        for key in ("knee_rmse_deg", "grf_vertical_r", "grf_vertical_rms_pct_bw", "grf_ap_r", "grf_ap_rms_pct_bw", "cop_rms_m"):
            assert np.isfinite(report[f"{tag}_{key}"]), key
    assert report["problem"] == "joint" and report["train"]["heel_strike_s"] > report["heldout"]["heel_strike_s"]
    assert report["heldout_knee_rmse_deg"] < min(report["swing"]["replay_heldout_rmse_deg"], report["swing"]["pendulum_heldout_rmse_deg"])
    assert report["train_grf_vertical_r"] > 0.9 and report["heldout_grf_vertical_r"] > 0.85
    assert (out / "joint_fit.png").stat().st_size > 10_000 and (out / "start-1").is_dir()
    # the stance's kinematic delay: the contact fit's scan on the training stance (docs/fitting.md)
    assert report["kinematic_delay_s"] == pytest.approx(-0.05) and len(report["delay_scan"]) == 12
    assert (out / "delay-50ms" / "start-0").is_dir() and any("kinematic delay -50 ms" in w for w in report["warnings"])


@pytest.mark.slow  # three runs of a short joint fit
def test_cli_joint_resume_after_an_interrupt_in_the_first_start(tmp_path, monkeypatch):
    """A joint fit interrupted (Ctrl-C) in its first start, before the second start has a
    checkpoint, resumes the first and runs the second from its start: the report of the
    uninterrupted fit."""
    from jaxmbd import cli

    argv = ["fit", "--problem", "joint", "--delay", "0", "--max-iter", "3", "--no-progress", "--out"]  # no scan: see the contact fit's test
    assert cli.main([*argv, str(tmp_path / "full")]) == 0
    assert run_interrupted([*argv, str(tmp_path / "cut")], monkeypatch, after_writes=2) == 130
    assert not (tmp_path / "cut" / "start-1").exists()
    assert cli.main(["fit", "--resume", str(tmp_path / "cut"), "--no-progress"]) == 0
    full, resumed = (json.loads((tmp_path / t / "fit_report.json").read_text()) for t in ("full", "cut"))
    assert resumed["fit"] == full["fit"]
    assert [resumed[k] for k in ("heldout_knee_rmse_deg", "heldout_grf_vertical_r", "heldout_cop_rms_m")] == [
        full[k] for k in ("heldout_knee_rmse_deg", "heldout_grf_vertical_r", "heldout_cop_rms_m")]
