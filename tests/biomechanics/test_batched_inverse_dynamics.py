"""Many OpenSim trials of one model through one compiled engine program: windows of different
lengths of OpenSim's subject01 walk in one batch, each against OpenSim's own inverse dynamics of
those files; padding to length buckets leaves the reactions exact; programs are reused by
structure, not by values, and the least recently used dropped beyond `PROGRAMS_KEPT`; the traced
programs kept on disk by the command line, named by the model structure alone."""

import os
import warnings

import equinox as eqx
import jax
import numpy as np
import pytest
from helpers import driven_pendulum
from helpers.paths import SHARED_ABSENT, SUBJECT01

import jaxmbd
from jaxmbd import inverse_dynamics
from jaxmbd.biomech import batched, opensim_inverse_dynamics, opensim_inverse_dynamics_batch
from jaxmbd.datasets import read_storage

S01 = str(SUBJECT01)
needs_s01 = pytest.mark.skipif(not os.path.isdir(S01), reason=SHARED_ABSENT)
f = lambda name: os.path.join(S01, name)
#: (t0, t1) s: 25, 75, 79 and 151 samples, in the length buckets 32, 96, 96 and 192.
WINDOWS = [(0.6, 1.0), (0.618, 1.853), (1.0, 2.3), (None, None)]


def _trial(t0, t1):
    return dict(model=f("subject01.osim"), coordinates=f("subject01_walk_IK.mot"), external_loads=f("subject01_walk_grf.xml"), t0=t0, t1=t1)


def _quiet(call, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return call(*args, **kw)


def test_buckets_hold_every_length_with_at_most_half_again():
    for n in range(1, 3000):
        size = batched.bucket(n)
        assert n <= size <= max(1.5 * n, n + 1), n
    assert [batched.bucket(n) for n in (1, 2, 3, 5, 7, 9, 13)] == [1, 2, 3, 6, 8, 12, 16]
    assert batched.bucket(151, 16) == 192 and batched.bucket(3, 16) == 16


@needs_s01
def test_batch_of_windows_matches_opensim():
    """Each window of one batch against OpenSim 4.6's ID of the whole file (both filter the
    whole file, so a window's moments are the whole trial's at its times)."""
    results = _quiet(opensim_inverse_dynamics_batch, [_trial(*w) for w in WINDOWS])
    ref = read_storage(f("subject01_walk_ID.sto"))
    assert [r.time.size for r in results] == [25, 75, 79, 151]
    for result in results:
        rows = np.asarray([int(np.argmin(np.abs(np.asarray(ref.time) - t))) for t in result.time])
        np.testing.assert_allclose(np.asarray(ref.time)[rows], result.time, atol=5e-6)  # the reference writes 6 decimals
        for k, column in enumerate(result.columns):
            theirs, ours = np.asarray(ref.column(column))[rows], result.values[:, k]
            rms = np.sqrt(np.mean((ours - theirs) ** 2)) / np.max(np.abs(theirs))
            assert rms <= 1e-4 and np.corrcoef(ours, theirs)[0, 1] >= 0.9999, (result.time.size, column, rms)
    engine = [r.report["engine"] for r in results]
    assert [e["padded_samples"] for e in engine] == [32, 96, 96, 192]
    assert engine[1]["batch"] == engine[2]["batch"] == 2 and engine[1] == engine[2]  # one call for the two of a bucket


@needs_s01
def test_padding_leaves_the_reactions_exact():
    """The batched, padded engine call against the engine's inverse dynamics of the trial's own model."""
    result = _quiet(opensim_inverse_dynamics, **_trial(0.6, 1.0))
    s = result.states
    assert result.model.drivers[0].function.t.shape[-1] == 25  # the result's model is the trial's, unpadded
    direct = np.asarray(inverse_dynamics(result.model, result.time, s.q, s.qd, s.qdd)["driver_reactions"])
    padded, info = batched.driver_reactions([result.model], [result.time], [(s.q, s.qd, s.qdd)])
    assert info[0]["padded_samples"] == 32 and info[0]["batch"] == 1
    np.testing.assert_allclose(padded[0], direct, rtol=1e-10, atol=1e-8)


@needs_s01
def test_programs_are_reused_by_structure_not_values():
    """Other data and another length in the same bucket: no new program."""
    _quiet(opensim_inverse_dynamics, **_trial(0.6, 1.0))  # 25 samples
    for window in ((1.2, 1.6), (1.0, 1.45)):  # 25 samples of other data, 28 samples
        result = _quiet(opensim_inverse_dynamics, **_trial(*window))
        assert result.report["engine"]["compile_s"] == 0.0 and result.report["engine"]["padded_samples"] == 32


@needs_s01
def test_traced_programs_kept_on_disk(tmp_path, monkeypatch):
    """A new process (here: an emptied program table) reads the traced program back; a damaged file is traced again."""
    batched.use_program_cache(tmp_path)
    try:
        monkeypatch.setattr(batched, "_PROGRAMS", {})
        first = _quiet(opensim_inverse_dynamics, **_trial(0.6, 1.0))
        (kept,) = tmp_path.glob("*.jaxexport")
        monkeypatch.setattr(batched, "_PROGRAMS", {})
        np.testing.assert_array_equal(_quiet(opensim_inverse_dynamics, **_trial(0.6, 1.0)).values, first.values)
        kept.write_bytes(b"not a program")
        monkeypatch.setattr(batched, "_PROGRAMS", {})
        np.testing.assert_array_equal(_quiet(opensim_inverse_dynamics, **_trial(0.6, 1.0)).values, first.values)
        assert kept.stat().st_size > 1000  # written again
    finally:
        batched.use_program_cache(None)


def _pendulum_trial(n, length=0.8, mass=1.3):
    """(model, times, motion) of the driven pendulum of `helpers` along its driver: n samples 0.01 s apart."""
    model, _, _ = driven_pendulum(length, mass)
    sol = jaxmbd.kinematics(model, 0.01 * (n - 1), 0.01)
    return model, np.asarray(sol.t), (np.asarray(sol.q), np.asarray(sol.qd), np.asarray(sol.qdd))


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_program_table_drops_the_least_recently_used(monkeypatch):
    """With room for two programs: trials in the length buckets 16, 24, 16 again and 32 compile
    three programs and drop bucket 24's, the least recently used; bucket 16's is still served."""
    monkeypatch.setattr(batched, "_PROGRAMS", {})
    monkeypatch.setattr(batched, "PROGRAMS_KEPT", 2)

    def compile_s(n):
        model, t, motion = _pendulum_trial(n)
        _, (info,) = batched.driver_reactions([model], [t], [motion])
        return info["compile_s"]

    assert [compile_s(n) > 0.0 for n in (10, 20, 12, 30)] == [True, True, False, True]
    assert len(batched._PROGRAMS) == 2
    assert compile_s(14) == 0.0 and compile_s(22) > 0.0  # 16 kept, 24 dropped


def test_kept_program_names_the_structure_not_the_objects(tmp_path):
    """Two pendulums built apart, of other values, share one kept-program name, and another
    structure has another; a static sentinel whose text holds its address (as `object()`'s) is
    named by its type, and a structure holding a function gets no name (nothing stable names it)."""

    class Sentinel:
        pass

    class Tagged(eqx.Module):
        model: jaxmbd.Model
        tag: object = eqx.field(static=True)

    key = lambda tree: batched._serialized_path(jax.tree_util.tree_structure(tree), ((2,), "<f8"))
    batched.use_program_cache(tmp_path)
    try:
        pendulum, other = _pendulum_trial(3)[0], _pendulum_trial(3, length=1.1, mass=2.0)[0]
        assert key(pendulum) is not None and key(pendulum) == key(other)
        assert key(pendulum) != key(jaxmbd.models.double_pendulum())
        assert " at 0x" in repr(Sentinel())
        tagged = key(Tagged(pendulum, Sentinel()))
        assert tagged is not None and tagged == key(Tagged(other, Sentinel())) != key(pendulum)
        assert key(Tagged(pendulum, lambda t: t)) is None
    finally:
        batched.use_program_cache(None)


def test_command_line_cache_leaves_the_users_jax_folder(tmp_path, monkeypatch):
    import jax

    from jaxmbd.biomech.cli import use_compilation_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "mine"))
        use_compilation_cache()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "mine")
        assert batched._FOLDER[0] == tmp_path / "jaxmbd" / "programs"
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
        batched.use_program_cache(None)


def test_bad_trials_are_refused():
    with pytest.raises(TypeError, match="setup path or a dict"):
        opensim_inverse_dynamics_batch([3])
    with pytest.raises(TypeError, match=r"unknown trial argument\(s\) \['ik'\]"):
        opensim_inverse_dynamics_batch([dict(ik="x.mot")])
    with pytest.raises(ValueError, match="2 models, 1 time vectors"):
        batched.driver_reactions([None, None], [np.zeros(3)], [None, None])
