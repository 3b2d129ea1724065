"""Sweep output folders, nothing lost and nothing mixed (jaxmbd.fitting.sweep.store, .table, .lock): resume after
a kill, a changed configuration or a second sweep refused with the changed key, the writer lock,
a full disk during a rewrite or an append, and design values outside their physical range."""

import errno
import os
import shutil
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from jaxmbd import files
from jaxmbd.fitting.sweep import Analysis, Design, Metrics, Variable, lower_bound, read_table, sweep

import jaxmbd

# the slider-crank sweep of tests/sweep/test_sweep.py (one compile for both files)
PIN = "joints.crank-pin.points_i[0]"
KIN = Analysis("kinematics", t1=1.0, dt=0.01)
MODEL = jaxmbd.models.slider_crank()


def _design(max_=0.4):
    return Design([Variable(PIN, 0.0, max_, n=7, name="pin", unit="m")])


def _run(out, design=None, analysis=KIN, **kw):
    design = design or _design()
    return sweep(MODEL, design, design.grid(), analysis, out=out, chunk=2, progress=False, **kw)


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """An uninterrupted sweep's folder (7 designs, 4 chunks) and the text of its table."""
    out = tmp_path_factory.mktemp("full")
    _run(out)
    return out, (out / "sweep.csv").read_bytes()


def _copy(full, tmp_path, rows=None, cut=0):
    """A copy of the full folder whose table keeps the header and `rows` rows, then `cut`
    characters of the next one (a sweep killed while writing it)."""
    out = tmp_path / "copy"
    shutil.copytree(full[0], out)
    if rows is not None:
        lines = full[1].splitlines(keepends=True)
        (out / "sweep.csv").write_bytes(b"".join(lines[: rows + 1]) + lines[rows + 1][:cut])
    return out


def _no_temporaries(out):
    return not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]


# resume --------------------------------------------------------------------------------------------
def test_resume_after_a_kill_equals_the_uninterrupted_table_row_for_row(full, tmp_path):
    out = _copy(full, tmp_path, rows=3, cut=12)
    with pytest.warns(UserWarning, match="cut line"):
        _run(out, resume=True)
    assert (out / "sweep.csv").read_bytes() == full[1]
    assert not (out / ".lock").exists() and _no_temporaries(out)


def test_resume_appends_to_the_same_file_and_keeps_its_rows(full, tmp_path):
    out = _copy(full, tmp_path, rows=4)
    inode = (out / "sweep.csv").stat().st_ino
    lines = (out / "sweep.csv").read_text().splitlines(keepends=True)
    header = lines[0].strip().split(",")
    first = lines[1].strip().split(",")
    first[header.index("motor_reaction_peak")] = "12345.0"  # a kept row is never recomputed
    lines[1] = ",".join(first) + "\n"
    (out / "sweep.csv").write_text("".join(lines))
    table = _run(out, resume=True)
    assert (out / "sweep.csv").stat().st_ino == inode  # appended, never rewritten
    assert table["motor_reaction_peak"][0] == 12345.0 and list(table["index"]) == list(range(7))


def test_changed_configuration_is_refused_naming_the_changed_key(full, tmp_path):
    out = _copy(full, tmp_path)
    with pytest.raises(jaxmbd.ModelError, match=r"cannot resume.*design\[0\]\.max: 0\.4 -> 0\.3"):
        _run(out, _design(0.3), resume=True)
    with pytest.raises(jaxmbd.ModelError, match=r"cannot resume.*analysis\.t1: 1\.0 -> 0\.5"):
        _run(out, analysis=Analysis("kinematics", t1=0.5, dt=0.01), resume=True)
    with pytest.raises(jaxmbd.ModelError, match=r"cannot resume.*metrics\.joints: True -> False"):
        sweep(MODEL, _design(), _design().grid(), KIN, Metrics(joints=False), out=out, resume=True, progress=False)
    heavy = MODEL.replace(mass=MODEL.mass * 2)
    with pytest.raises(jaxmbd.ModelError, match=r"cannot resume.*model: sha256"):
        sweep(heavy, _design(), _design().grid(), KIN, out=out, resume=True, progress=False)
    assert (out / "sweep.csv").read_bytes() == full[1]


def test_cli_resume_with_a_changed_range_is_one_error_line(full, tmp_path, capsys):
    from jaxmbd.cli import main

    out = _copy(full, tmp_path)
    config = tmp_path / "crank.toml"
    config.write_text(textwrap.dedent(f"""
        model = "slider-crank"
        [analysis]
        type = "kinematics"
        [[design]]
        path = "{PIN}"
        name = "pin"
        unit = "m"
        min = 0.0
        max = 0.2
        n = 7
    """))
    assert main(["sweep", str(config), "--out", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cannot resume" in err and "design[0].max: 0.4 -> 0.2" in err
    assert (out / "sweep.csv").read_bytes() == full[1]


# two sweeps into one folder --------------------------------------------------------------------------
def test_a_second_sweep_of_another_configuration_is_refused(full, tmp_path):
    out = _copy(full, tmp_path, rows=3)  # partial or complete: both refused
    before = (out / "sweep.csv").read_bytes()
    with pytest.raises(jaxmbd.ModelError, match=r"another configuration.*design\[0\]\.max.*another --out"):
        _run(out, _design(0.3))
    assert (out / "sweep.csv").read_bytes() == before
    (out / "sweep_meta.json").unlink()  # a table whose configuration is unknown
    with pytest.raises(jaxmbd.ModelError, match="no sweep_meta.json"):
        _run(out, resume=True)


def test_the_same_configuration_without_resume_runs_again(full, tmp_path):
    out = _copy(full, tmp_path, rows=2, cut=5)
    _run(out)
    assert (out / "sweep.csv").read_bytes() == full[1]


def test_processes_of_one_sweep_share_the_folder_and_merge(full, tmp_path, monkeypatch):
    import jax
    from jaxmbd.fitting.sweep import merge_tables

    monkeypatch.setattr(jax, "process_count", lambda: 2)
    monkeypatch.setattr(jax, "process_index", lambda: 0)
    _run(tmp_path)
    monkeypatch.setattr(jax, "process_index", lambda: 1)
    with pytest.raises(jaxmbd.ModelError, match="another configuration"):  # a shard of another sweep
        _run(tmp_path, _design(0.3))
    _run(tmp_path)
    assert (tmp_path / "sweep-0.csv").is_file() and (tmp_path / "sweep-1.csv").is_file()
    assert merge_tables(tmp_path)["pin"].tolist() == read_table(full[0] / "sweep.csv")["pin"].tolist()


# the lock --------------------------------------------------------------------------------------------
def test_a_lock_held_by_a_live_process_is_refused(full, tmp_path):
    out = _copy(full, tmp_path)
    (out / ".lock").write_text(f"{os.getpid()} {socket.gethostname()}\n")
    with pytest.raises(jaxmbd.ModelError, match=rf"another sweep \(pid {os.getpid()}"):
        _run(out, resume=True)
    assert (out / ".lock").exists() and (out / "sweep.csv").read_bytes() == full[1]


def test_a_stale_lock_is_taken_over_with_a_warning(full, tmp_path):
    out = _copy(full, tmp_path)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)  # exited and reaped: no such process
    (out / ".lock").write_text(f"{pid} {socket.gethostname()}\n")
    with pytest.warns(UserWarning, match=f"stale lock of pid {pid}"):
        table = _run(out, resume=True)
    assert len(table["index"]) == 7 and not (out / ".lock").exists()


# a full disk -----------------------------------------------------------------------------------------
def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _replace_failing_on(name):
    replace = os.replace

    def failing(src, dst):
        if os.path.basename(dst) == name:
            _enospc()
        replace(src, dst)

    return failing


def test_a_full_disk_while_resume_rewrites_the_table_keeps_every_row(full, tmp_path, monkeypatch):
    out = _copy(full, tmp_path, rows=4, cut=7)
    before = (out / "sweep.csv").read_bytes()
    monkeypatch.setattr(files.os, "replace", _replace_failing_on("sweep.csv"))
    with pytest.raises(OSError, match="No space left"), pytest.warns(UserWarning, match="cut line"):
        _run(out, resume=True)
    assert (out / "sweep.csv").read_bytes() == before and _no_temporaries(out)
    assert list(read_table(out / "sweep.csv")["index"]) == [0, 1, 2, 3]
    monkeypatch.undo()
    with pytest.warns(UserWarning, match="cut line"):
        _run(out, resume=True)
    assert (out / "sweep.csv").read_bytes() == full[1]


def test_a_full_disk_while_appending_keeps_the_rows_before(full, tmp_path, monkeypatch):
    out = _copy(full, tmp_path, rows=3)
    table_inode = (out / "sweep.csv").stat().st_ino
    fsync = os.fsync

    def failing(fd):
        if os.fstat(fd).st_ino == table_inode:
            _enospc()
        fsync(fd)

    monkeypatch.setattr(files.os, "fsync", failing)
    with pytest.raises(OSError, match="No space left"):
        _run(out, resume=True)
    kept = (out / "sweep.csv").read_bytes()
    assert full[1].startswith(kept) and len(read_table(out / "sweep.csv")["index"]) >= 3


# physical ranges -------------------------------------------------------------------------------------
def test_a_negative_coupler_mass_is_refused_before_running(tmp_path):
    design = Design([Variable("bodies.coupler.mass", -1.0, 1.0, n=3, name="coupler_mass")])
    with pytest.raises(jaxmbd.ModelError, match=r"'coupler_mass'.*design index 0 has the value -1\.0.*> 0.*2 of 3"):
        sweep(jaxmbd.models.four_bar(), design, design.grid(), KIN, out=tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


def test_physical_ranges_of_springs_lengths_and_points():
    spring = jaxmbd.models.spring_pendulum()
    assert lower_bound(spring, "forces.spring.k") == (0.0, False)
    assert lower_bound(spring, "forces.spring.l0") == (0.0, False)
    assert lower_bound(spring, "bodies.rod.inertia") == (0.0, True)
    assert lower_bound(MODEL, PIN) is None  # a point may lie on either side
    design = Design([Variable("forces.spring.k", -5.0, 5.0)])
    with pytest.raises(jaxmbd.ModelError, match=r"forces\.spring\.k.*design index 1 has the value -2\.0.*>= 0"):
        sweep(spring, design, [[1.0], [-2.0]], Analysis("simulate", t1=0.1), out="unused", progress=False)
    with pytest.raises(jaxmbd.ModelError, match="nan.*finite"):
        sweep(MODEL, _design(), [[np.nan]], KIN, out="unused", progress=False)


def test_design_optimisation_refuses_a_range_reaching_below_the_physical_one():
    from jaxmbd.fitting.sweep.optimize import optimize_designs

    design = Design([Variable("bodies.coupler.mass", -1.0, 2.0)])
    with pytest.raises(jaxmbd.ModelError, match="range min"):
        optimize_designs(jaxmbd.models.four_bar(), design, KIN, "motor_reaction_peak", [[1.0]])



def test_alternating_sweeps_keep_their_compiled_evaluators():
    """Two configurations run in turn in one process compile once each (the evaluator cache
    keeps several, least recently used dropped first)."""
    from jaxmbd.fitting.sweep import run

    one = run._cached_evaluator(MODEL, _design(), KIN, Metrics())
    other = run._cached_evaluator(MODEL, _design(), Analysis("kinematics", t1=0.5, dt=0.01), Metrics())
    assert run._cached_evaluator(MODEL, _design(), KIN, Metrics()) is one
    assert other is not one
    for k in range(run.EVALUATORS_KEPT):
        run._cached_evaluator(MODEL, _design(), Analysis("kinematics", t1=0.1 * (k + 1), dt=0.01), Metrics())
    assert run._cached_evaluator(MODEL, _design(), KIN, Metrics()) is not one, "the oldest entry is dropped"
