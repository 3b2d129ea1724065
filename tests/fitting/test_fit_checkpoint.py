"""Fit checkpoints: a fit interrupted at any write and resumed ends where an uninterrupted one
does (Levenberg-Marquardt, Adam, L-BFGS); corrupt, foreign or changed-configuration checkpoints
are refused with the file named; result files are written atomically."""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd import cli
from jaxmbd.fitting import Parameter, ParameterSet, least_squares, minimize
from jaxmbd.fitting import cli as fit_cli
from jaxmbd.fitting import optimize
from jaxmbd.fitting.optimize import CHECKPOINT, CheckpointError

X = np.linspace(0.0, 2.0, 30)
Y = 1.5 + 0.7 * X + 0.05 * np.random.default_rng(0).normal(size=X.size)


class Killed(Exception):
    """Stands for kill -9 during a fit."""


def _params(transform="log"):
    model = jaxmbd.models.spring_pendulum(k=1.0, c=1.0)
    return ParameterSet(model, [Parameter("forces.spring.k", transform=transform), Parameter("forces.spring.c")])


def _residuals(params, y=Y):
    """Nonlinear in z, so that the optimisers need several iterations."""
    def residuals(z):
        v = jnp.stack(list(params.values(z).values()))
        return jnp.exp(0.3 * v[0]) + v[1] * X - y

    return residuals


def _kill_at(monkeypatch, k, during):
    """Make the k-th checkpoint write raise: after the file is in place, or before (during)."""
    real, calls = optimize.write_atomic, []

    def write(path, data):
        calls.append(path)
        if during and len(calls) == k:
            raise Killed
        real(path, data)
        if len(calls) == k:
            raise Killed

    monkeypatch.setattr(optimize, "write_atomic", write)


def _same(resumed, full):
    assert resumed.status == full.status and resumed.message == full.message
    assert resumed.history == full.history
    np.testing.assert_allclose(resumed.z, full.z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(list(resumed.values.values()), list(full.values.values()), rtol=0, atol=1e-12)


def _fits():
    """{name: fit(params, **options)} for each optimiser; Levenberg-Marquardt and Adam stop by
    their in-loop convergence tests (at iterations 6 and 59), L-BFGS by `steps`."""
    lm = lambda params, **kw: least_squares(_residuals(params), params, tol=1e-8, progress=False, **kw)
    loss = lambda params: (lambda z: 0.5 * jnp.sum(_residuals(params)(z) ** 2))
    adam = lambda params, **kw: minimize(loss(params), params, optimizer="adam", steps=60, learning_rate=0.1, tol=1e-2, progress=False, **kw)
    lbfgs = lambda params, **kw: minimize(loss(params), params, optimizer="lbfgs", steps=15, progress=False, **kw)
    return {"lm": lm, "adam": adam, "lbfgs": lbfgs}


# L-BFGS's compile with its line search takes ~20 s per fit: in the slow set
KILLS = [(m, at, during) for m in ("lm", "adam") for at in (4, "last") for during in (False, True)]
KILLS += [pytest.param("lbfgs", 4, False, marks=pytest.mark.slow)]


@pytest.mark.parametrize(("method", "at", "during"), KILLS, ids=lambda v: str(v))
def test_resume_after_a_kill_equals_the_uninterrupted_fit(tmp_path, monkeypatch, method, at, during):
    """Killed at the `at`-th checkpoint write (the last one of the fit too), as it completes or
    before its file is in place."""
    fit, params = _fits()[method], _params()
    full = fit(params)
    assert len(full.history) > 5 and full.status == ("max_iter" if method == "lbfgs" else "converged")
    k = len(full.history) if at == "last" else at
    with monkeypatch.context() as m:
        _kill_at(m, k, during)
        with pytest.raises(Killed):
            fit(params, out=tmp_path)
    saved = json.loads((tmp_path / CHECKPOINT).read_text())["payload"]
    assert saved["iteration"] == k - during
    _same(fit(params, out=tmp_path, resume=True), full)


KILL_9 = """
import os, signal, sys
import jax
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, {tests!r})
import test_fit_checkpoint as t
from jaxmbd.fitting import optimize
real, calls = optimize.write_atomic, []
def write(path, data):
    real(path, data)
    calls.append(path)
    if len(calls) == 7:
        os.kill(os.getpid(), signal.SIGKILL)
optimize.write_atomic = write
t._fits()["adam"](t._params(), out={out!r})
"""


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_resume_after_kill_9_of_an_adam_fit(tmp_path):
    """A real kill -9 of another process right after its 7th checkpoint."""
    script = textwrap.dedent(KILL_9).format(tests=os.path.dirname(__file__), out=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert json.loads((tmp_path / CHECKPOINT).read_text())["payload"]["iteration"] == 7
    params = _params()
    _same(_fits()["adam"](params, out=tmp_path, resume=True), _fits()["adam"](params))


@pytest.mark.parametrize("method", ["lm", "adam"])
def test_resume_of_a_finished_fit_returns_it(tmp_path, method):
    fit, params = _fits()[method], _params()
    full = fit(params, out=tmp_path)
    _same(fit(params, out=tmp_path, resume=True), full)


def test_leftover_temporary_file_is_ignored(tmp_path, monkeypatch):
    fit, params = _fits()["adam"], _params()
    full = fit(params)
    with monkeypatch.context() as m:
        _kill_at(m, 6, during=True)
        with pytest.raises(Killed):
            fit(params, out=tmp_path)
    (tmp_path / f".{CHECKPOINT}.123.deadbeef.tmp").write_bytes(b'{"format": "half written')
    _same(fit(params, out=tmp_path, resume=True), full)


def test_larger_max_iter_continues_a_levenberg_marquardt_fit(tmp_path):
    fit, params = _fits()["lm"], _params()
    full = fit(params)
    assert fit(params, out=tmp_path, max_iter=2).status == "max_iter"
    _same(fit(params, out=tmp_path, resume=True), full)


def _checkpoint(tmp_path):
    """A two-parameter Levenberg-Marquardt checkpoint after 2 iterations: its path and document."""
    _fits()["lm"](_params(), out=tmp_path, max_iter=2)
    path = tmp_path / CHECKPOINT
    return path, json.loads(path.read_text())


def _resealed(document, **changes):
    """The document with payload entries changed and a valid checksum again."""
    document["payload"].update(changes)
    document["sha256"] = optimize._sha256(document["payload"])
    return json.dumps(document)


def _edits(document):
    z = document["payload"]["z"]
    tampered = json.loads(json.dumps(document))
    tampered["payload"]["z"][0] += 1e-3
    return {
        "garbage": (b"\x00\xff\x13garbage", "not a readable fit checkpoint"),
        "empty": (b"", "not a readable fit checkpoint"),
        "truncated": (json.dumps(document)[:200].encode(), "not a readable fit checkpoint"),
        "checksum": (json.dumps(tampered).encode(), "checksum mismatch"),
        "parameter-count": (_resealed(document, z=z + [0.5]).encode(), "z holds 3 values, this fit has 2 parameters"),
        "non-finite": (_resealed(document, z=[float("nan"), z[1]]).encode(), "z has non-finite values"),
        "history": (_resealed(document, iteration=5).encode(), "history is not iterations 1 to 5"),
        "old-two-file": (json.dumps({"method": "levenberg-marquardt", "names": ["a", "b"], "z": z}).encode(), "two-file checkpoint"),
    }


@pytest.mark.parametrize("edit", ["garbage", "empty", "truncated", "checksum", "parameter-count", "non-finite", "history", "old-two-file"])
def test_corrupt_checkpoint_is_refused_naming_the_file(tmp_path, edit):
    path, document = _checkpoint(tmp_path)
    data, expected = _edits(document)[edit]
    path.write_bytes(data)
    with pytest.raises(CheckpointError, match=re.escape(str(path))) as e:
        _fits()["lm"](_params(), out=tmp_path, resume=True)
    assert expected in str(e.value)
    assert isinstance(e.value, ValueError)


def test_corrupt_optimiser_state_is_refused(tmp_path):
    params = _params()
    _fits()["adam"](params, out=tmp_path)
    path = tmp_path / CHECKPOINT
    document = json.loads(path.read_text())
    solver = dict(document["payload"]["solver"], state=document["payload"]["solver"]["state"][:2])
    path.write_text(_resealed(document, solver=solver))
    with pytest.raises(CheckpointError, match="the optimiser state has 2 leaves, this optimiser 4"):
        _fits()["adam"](params, out=tmp_path, resume=True)


def test_changed_configuration_is_refused_saying_what_changed(tmp_path):
    params = _params()
    residuals = _residuals(params)
    least_squares(residuals, params, out=tmp_path, max_iter=2, progress=False)
    with pytest.raises(CheckpointError, match=r"tol: 1e-10 in the checkpoint, 1e-06 now"):
        least_squares(residuals, params, out=tmp_path, tol=1e-6, resume=True, progress=False)
    with pytest.raises(CheckpointError, match=r"names: 2 \[.*\] in the checkpoint, 1 \['forces.spring.k'\] now"):
        fewer = ParameterSet(params.model, [Parameter("forces.spring.k", transform="log")])
        least_squares(lambda z: z, fewer, out=tmp_path, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="parameters: .*'log'.*'softplus'"):
        other = _params("softplus")
        least_squares(_residuals(other), other, out=tmp_path, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="the data or the model changed"):
        least_squares(_residuals(params, Y + 0.1), params, out=tmp_path, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="method: 'levenberg-marquardt' in the checkpoint, 'optax-adam' now"):
        minimize(lambda z: jnp.sum(residuals(z) ** 2), params, out=tmp_path, resume=True, progress=False)


def test_changed_adam_options_and_data_arrays_are_refused(tmp_path):
    params = _params()
    loss = lambda z: 0.5 * jnp.sum(_residuals(params)(z) ** 2)
    minimize(loss, params, steps=20, out=tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="learning_rate: 0.01 in the checkpoint, 0.1 now"):
        minimize(loss, params, steps=20, learning_rate=0.1, out=tmp_path, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="steps: 20 in the checkpoint, 30 now"):
        minimize(loss, params, steps=30, out=tmp_path, resume=True, progress=False)
    with_args = lambda z, y: _residuals(params, y)(z)
    least_squares(with_args, params, args=(jnp.asarray(Y),), out=tmp_path, max_iter=2, progress=False)
    with pytest.raises(CheckpointError, match="data_sha256"):
        least_squares(with_args, params, args=(jnp.asarray(Y) + 1.0,), out=tmp_path, resume=True, progress=False)


def test_checkpoint_of_a_fit_that_closed_over_its_data_resumes_with_the_data_as_arguments(tmp_path):
    """A checkpoint written with the data closed over (no data digest) resumes a fit that takes
    the same data as arguments, as an uninterrupted fit ends; other data fail its loss check."""
    params = _params()
    with_args = lambda z, y: _residuals(params, y)(z)
    full = least_squares(with_args, params, args=(jnp.asarray(Y),), progress=False)
    least_squares(_residuals(params, Y), params, out=tmp_path, max_iter=2, progress=False)
    resumed = least_squares(with_args, params, args=(jnp.asarray(Y),), out=tmp_path, resume=True, progress=False)
    np.testing.assert_allclose(resumed.z, full.z, rtol=1e-10)
    assert len(resumed.history) == len(full.history)
    least_squares(_residuals(params, Y), params, out=tmp_path, max_iter=2, progress=False)
    with pytest.raises(CheckpointError, match="the data or the model changed"):
        least_squares(with_args, params, args=(jnp.asarray(Y) + 0.1,), out=tmp_path, resume=True, progress=False)


def test_resume_without_checkpoint_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / CHECKPOINT))):
        _fits()["lm"](_params(), out=tmp_path, resume=True)


def test_result_files_are_written_without_temporaries(tmp_path):
    fit = _fits()["lm"](_params())
    fit.write(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["correlation.png", "fit_result.json", "history.csv", "loss.png", "parameters.csv"]
    assert (tmp_path / "history.csv").read_text().splitlines()[0] == "iteration,loss"


def _one_line_error(capsys, *paths):
    err = capsys.readouterr().err
    assert err.startswith("jaxmbd: error: ") and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert all(str(p) in err for p in paths), err
    return err


def test_cli_resume_with_a_corrupt_checkpoint_is_one_line(tmp_path, capsys):
    options = dict.fromkeys(fit_cli.OPTIONS) | {"problem": "swing", "trial": "csu", "offset_torque": False, "optimizer": "lm",
                                                 "max_iter": 2, "free": "forces.knee.k,forces.knee.c,forces.knee.theta0"}  # fmt: skip
    (tmp_path / "fit_config.json").write_text(json.dumps(options))
    (tmp_path / CHECKPOINT).write_bytes(b"PK\x03\x04 not a zip either")
    assert cli.main(["fit", "--resume", str(tmp_path), "--no-progress"]) == 2
    assert "not a readable fit checkpoint" in _one_line_error(capsys, tmp_path / CHECKPOINT)


@pytest.mark.parametrize("missing", [{"friction", "stance"}, {"stance"}], ids=["before --friction", "before --stance"])
def test_cli_resumes_a_folder_saved_before_an_option_existed(tmp_path, capsys, missing):
    """A fit_config.json written before `--friction` or `--stance` existed is read with their
    defaults: the resume goes on to the checkpoint (corrupt here), not to a refusal of the
    configuration."""
    options = dict.fromkeys(set(fit_cli.OPTIONS) - missing) | {"problem": "swing", "trial": "csu", "offset_torque": False,
                                                                  "optimizer": "lm", "max_iter": 2}  # fmt: skip
    (tmp_path / "fit_config.json").write_text(json.dumps(options))
    (tmp_path / CHECKPOINT).write_bytes(b"not json")
    assert cli.main(["fit", "--resume", str(tmp_path), "--no-progress"]) == 2
    assert "not a readable fit checkpoint" in _one_line_error(capsys, tmp_path / CHECKPOINT)


def test_cli_resume_with_a_corrupt_config_is_one_line(tmp_path, capsys):
    (tmp_path / "fit_config.json").write_text('{"problem": "swi')
    assert cli.main(["fit", "--resume", str(tmp_path), "--no-progress"]) == 2
    _one_line_error(capsys, tmp_path / "fit_config.json")
    (tmp_path / "fit_config.json").write_text('{"problem": "swing"}')
    assert cli.main(["fit", "--resume", str(tmp_path), "--no-progress"]) == 2
    assert "missing ['delay', 'free'," in _one_line_error(capsys, tmp_path / "fit_config.json")
