"""The knee-swing fit (jaxmbd.fitting.problems.knee_swing): the model against the data's geometry, synthetic recovery of the
knee spring-damper, the identifiability report on the mass properties, and `jaxmbd fit`."""

import importlib.resources
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd.datasets import embedded_path
from jaxmbd import cli
from jaxmbd.fitting import ParameterSet, least_squares
from jaxmbd.fitting.losses import angle_tracking
from jaxmbd.fitting.params import to_unconstrained
from jaxmbd.fitting.problems import knee_swing, knee_swing_data

TRUE = {"forces.knee.k": 12.0, "forces.knee.c": 0.6, "forces.knee.theta0": 0.8}


@pytest.fixture(scope="module")
def swings():
    return knee_swing_data.csu_swings()


def test_initial_state_satisfies_the_constraints(swings):
    """The toe-off state built from the measured angles closes both joints and every driver,
    positions and velocities (independently of the engine's own assembly)."""
    for s in swings:
        model = knee_swing.swing_model(s)
        system = jaxmbd.constraint_system(model, model.q0, model.qd0, 0.0)
        assert float(jnp.max(jnp.abs(system.phi))) < 1e-12
        assert float(jnp.max(jnp.abs(system.jac @ model.qd0.reshape(-1) + system.phi_t))) < 1e-10
        assert model.ndof == 1
        # measured flexion at toe-off is the model's phi_thigh - phi_shank
        assert float(model.q0[0, 2] - model.q0[1, 2]) == pytest.approx(s.knee[0], abs=1e-12)


def test_replay_is_exact_on_itself(swings):
    train, _ = swings
    np.testing.assert_allclose(knee_swing_data.replay(train, train), train.knee, atol=1e-15)


def _synthetic(train, noise_deg, seed=0):
    model = knee_swing.swing_model(train, k=TRUE["forces.knee.k"], c=TRUE["forces.knee.c"], theta0=TRUE["forces.knee.theta0"])
    knee, status = knee_swing.simulate_knee(model, train)
    assert int(status) == 0
    rng = np.random.default_rng(seed)
    return np.asarray(knee) + np.deg2rad(noise_deg) * rng.normal(size=knee.shape)


@pytest.fixture(scope="module")
def spring_problem(swings):
    """The knee spring-damper alone free (segments known), one compiled residual (z, data)."""
    train, _ = swings
    params = ParameterSet(knee_swing.swing_model(train), knee_swing.default_parameters(train, free=list(TRUE)))
    residuals = jax.jit(lambda z, measured: angle_tracking(knee_swing.simulate_knee(params.apply(None, z), train)[0][1:], measured[1:]))
    z0 = jnp.asarray([to_unconstrained(p.transform, 1.3 * TRUE[p.label], p.label) for p in params.parameters])
    return params, residuals, z0


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_synthetic_recovery_of_the_knee_spring(swings, spring_problem):
    """Simulated with known k, c, theta0 on the measured thigh motion, start 30 % away. Without
    noise the fit recovers them to 1e-6. With 0.5 deg noise the errors stay within three standard
    errors; those are k 4.6 %, c 8.8 %, theta0 1.6 % for this 0.41 s swing at 100 Hz (the
    errors reached: 0.8 %, 3.6 %, 0.2 %), so 1 % is not what such data can promise."""
    train, _ = swings
    params, residuals, z0 = spring_problem
    exact = least_squares(residuals, params, args=(jnp.asarray(_synthetic(train, 0.0)),), z0=z0, progress=False)
    assert exact.status == "converged"
    for name, value in TRUE.items():
        assert exact.values[name] == pytest.approx(value, rel=1e-6), name
    assert not [w for w in exact.identifiability if w.startswith("weakly")]  # correlated, but determined
    noisy = least_squares(residuals, params, args=(jnp.asarray(_synthetic(train, 0.5)),), z0=z0, progress=False)
    for name, value in TRUE.items():
        assert abs(noisy.values[name] - value) < 3 * noisy.stderr[name], (name, noisy.values[name], noisy.stderr[name])
    # the standard errors of this design (0.41 s at 100 Hz, 0.5 deg noise), relative
    np.testing.assert_allclose([noisy.stderr[n] / v for n, v in TRUE.items()], [0.046, 0.088, 0.016], rtol=0.1)


@pytest.mark.slow
def test_identifiability_flags_the_mass_scale(swings):
    """With the thigh's motion prescribed, shank mass, centre of mass and inertia together with
    the spring cannot all be told apart from one swing: the report must name them."""
    train, _ = swings
    measured = _synthetic(train, 0.0)
    free = ["bodies.shank.mass", "bodies.shank.com_shift", "bodies.shank.inertia", *TRUE]
    params = ParameterSet(knee_swing.swing_model(train, **{k.split(".")[-1]: v for k, v in TRUE.items()}), knee_swing.default_parameters(train, free=free))
    residuals = lambda z: jnp.concatenate([
        angle_tracking(knee_swing.simulate_knee(params.apply(None, z), train)[0][1:], measured[1:]), params.prior_residuals(z)
    ])  # fmt: skip
    result = least_squares(residuals, params, max_iter=1, progress=False, data_rows=len(measured) - 1)
    flagged = " ".join(result.identifiability)
    assert "bodies.shank.mass" in flagged and "bodies.shank.inertia" in flagged, result.identifiability


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_cli_fit_writes_its_report(tmp_path):
    out = tmp_path / "fit"
    assert cli.main(["fit", "--out", str(out), "--max-iter", "2", "--no-progress", "--free", "forces.knee.k,forces.knee.c,forces.knee.theta0"]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    for key in ("train_rmse_deg", "heldout_rmse_deg", "heldout_max_error_deg", "heldout_heel_strike_error_deg",
                "pendulum_heldout_rmse_deg", "replay_heldout_rmse_deg", "goals", "fit", "wall_time_s"):
        assert key in report, key
    assert report["train_rmse_deg"] < report["pendulum_train_rmse_deg"]
    for name in ("fit_result.json", "parameters.csv", "swing_fit.png", "loss.png", "correlation.png", "checkpoint.json", "fit_config.json"):
        assert (out / name).is_file(), name


@pytest.mark.slow  # a long study (a second fit): run by scripts/slow-tests
def test_cli_fit_resume_repeats_the_saved_options(tmp_path):
    """`jaxmbd fit --resume DIR` continues with the options saved in DIR (here the three free parameters)."""
    out = tmp_path / "fit"
    assert cli.main(["fit", "--out", str(out), "--max-iter", "2", "--no-progress", "--free", "forces.knee.k,forces.knee.c,forces.knee.theta0"]) == 0
    assert cli.main(["fit", "--resume", str(out), "--no-progress"]) == 0
    resumed = json.loads((out / "fit_report.json").read_text())
    assert len(resumed["fit"]["parameters"]) == 3


@pytest.mark.slow  # three runs of the default fit at 3 iterations (one compilation)
@pytest.mark.parametrize("after_writes", [5, 11])
def test_cli_fit_resumes_the_class_choice_and_the_folds(tmp_path, monkeypatch, after_writes):
    """The default swing fit interrupted (Ctrl-C) inside the class choice of the main fit (the
    passive candidate's checkpoints in select-passive/) or inside the second fold's choice
    (fold-0/select-linear/), and resumed: every fit continues from its own checkpoint or starts
    where it had none, and the report is that of the uninterrupted fit."""
    from helpers.interrupt import run_interrupted

    argv = ["fit", "--max-iter", "3", "--no-progress", "--out"]
    assert cli.main([*argv, str(tmp_path / "full")]) == 0
    assert run_interrupted([*argv, str(tmp_path / "cut")], monkeypatch, after_writes=after_writes) == 130
    cut = tmp_path / "cut"
    assert (cut / ("select-passive" if after_writes < 9 else "fold-0/select-linear") / "checkpoint.json").is_file()
    assert cli.main(["fit", "--resume", str(cut), "--no-progress"]) == 0
    full, resumed = (json.loads((tmp_path / t / "fit_report.json").read_text()) for t in ("full", "cut"))
    for key in ("fit", "model_selection", "leave_one_swing_out", "heldout_rmse_deg", "train_rmse_deg"):
        assert resumed[key] == full[key], key


def test_cli_fit_bad_free_parameter(tmp_path, capsys):
    assert cli.main(["fit", "--out", str(tmp_path), "--free", "bodies.knee.mass", "--no-progress"]) == 2
    assert "unknown free parameters ['bodies.knee.mass']" in capsys.readouterr().err


def test_csu_swings_read_a_trial_given_as_a_path():
    """A trial file given as a `pathlib.Path` is read like one given as a string (it was taken for a read trial)."""
    with importlib.resources.as_file(embedded_path().joinpath("rawdata.txt")) as path:
        from_path = knee_swing_data.csu_swings(pathlib.Path(path))
        from_str = knee_swing_data.csu_swings(str(path))
    for a, b in zip(from_path, from_str):
        np.testing.assert_array_equal(a.knee, b.knee)
        assert a.label == b.label


def test_cli_fit_setup_without_model(tmp_path, capsys):
    """A setup file that names no model is a configuration error naming the setup, not an internal error."""
    setup = tmp_path / "setup.xml"
    setup.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000"><InverseDynamicsTool name="id">'
                     "<coordinates_file>walk_ik.mot</coordinates_file></InverseDynamicsTool></OpenSimDocument>\n")  # fmt: skip
    assert cli.main(["fit", "--setup", str(setup), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"--setup {setup}: the setup names no model_file (or --model)" in err and "internal error" not in err


@pytest.mark.slow
def test_main_job_reaches_the_goals(tmp_path):
    """`jaxmbd fit` as README runs it (the class chosen from the training swings: passive in
    every fold). Reached (CPU, float64): training RMSE 0.13 deg, held-out 1.00 deg, largest error
    2.2 deg, unfitted pendulum 7.75 deg; replaying the training swing gives 1.59 deg, which the
    fit beats on both leave-one-swing-out folds."""
    assert cli.main(["fit", "--out", str(tmp_path), "--no-progress"]) == 0
    report = json.loads((tmp_path / "fit_report.json").read_text())
    assert report["model_selection"]["fold_classes"] == ["passive", "passive"], report["model_selection"]
    goals = report["goals"]
    assert goals["train_rmse_le_1deg"] and goals["heldout_rmse_le_2.5deg"]
    assert goals["heldout_max_and_heel_strike_error_le_5deg"] and goals["2x_better_than_pendulum"]
    assert goals["no_worse_than_replay"]
    assert all(f["rmse_deg"] < min(1.5, f["replay_rmse_deg"]) for f in report["leave_one_swing_out"]["folds"])


@pytest.mark.slow
def test_cli_residual_problem_on_subject01(tmp_path, monkeypatch, shared_datasets):
    """`jaxmbd fit --problem residual --trial opensim-subject01` through the registry's mirror."""
    monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(shared_datasets))
    assert cli.main(["fit", "--problem", "residual", "--trial", "opensim-subject01", "--out", str(tmp_path), "--no-progress"]) == 0
    report = json.loads((tmp_path / "fit_report.json").read_text())
    assert report["problem"] == "residual" and report["fit"]["status"] == "converged"
