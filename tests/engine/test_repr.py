"""Readable objects: Model and Solution reprs, Solution.table / to_csv / to_pandas."""

import csv
import math
import sys

import jax
import numpy as np
import pytest

import jaxmbd


@pytest.fixture(scope="module")
def four_bar(zoo):
    model = zoo("four-bar")
    return model, jaxmbd.kinematics(model, 0.05, 0.01)


def test_model_repr_lists_every_body_joint_driver_and_force(zoo):
    model = zoo("slider-crank")
    text = repr(model)
    lines = text.splitlines()
    assert lines[0] == "Model: 3 bodies, 9 constraint equations, 0 dof"
    for name in ("crank", "rod", "slider"):
        assert any(line.split()[:1] == [name] for line in lines)
    for name, family in (("crank-pivot", "revolute"), ("slide", "translational"), ("motor", "angle-driver")):
        assert any(line.split()[:2] == [name, family] for line in lines)
    spring = repr(zoo("spring-pendulum"))
    assert any(line.split()[:4] == ["spring", "SpringDamper", "ground", "-"] for line in spring.splitlines())


def test_model_repr_merges_multi_entry_joints(zoo):
    """An absolute joint fixing x, y and phi is one row with 3 equations."""
    lines = repr(zoo("knee-link")).splitlines()
    fix = [line.split() for line in lines if line.split()[:1] == ["fix-L1"]]
    assert fix == [["fix-L1", "absolute", "L1", "-", "ground", "3"]]


def test_solution_repr_has_time_range_samples_and_status(four_bar, zoo):
    _, kin = four_bar
    text = repr(kin)
    assert "t = 0 .. 0.05 s" in text and "6 samples" in text and "status: successful" in text
    locked = jaxmbd.kinematics(zoo("knee-link"), 1.0, 0.01, throw=False)
    t_fail = float(locked.t_fail)
    assert repr(locked).endswith(f"status: {jaxmbd.RESULTS.messages[int(locked.status)]} at t = {t_fail:.6g} s (see raise_for_status())")
    assert 0 < t_fail < 1


def test_csv_equals_solution_arrays(four_bar, tmp_path):
    model, kin = four_bar
    path = kin.to_csv(tmp_path / "out" / "kin.csv", model=model)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    col = {name: data[:, k] for k, name in enumerate(header)}
    ns = len(kin.t)
    assert data.shape[0] == ns
    np.testing.assert_array_equal(col["t_s"], np.asarray(kin.t))  # exact: round-trip float64
    for b, body in enumerate(kin.body_names):
        for k, comp in enumerate(("x_m", "y_m", "phi_rad")):
            np.testing.assert_array_equal(col[f"{body}.{comp}"], np.asarray(kin.q)[:, b, k])
        np.testing.assert_array_equal(col[f"{body}.phid_rad_per_s"], np.asarray(kin.qd)[:, b, 2])
        np.testing.assert_array_equal(col[f"{body}.xdd_m_per_s2"], np.asarray(kin.qdd)[:, b, 0])
    c = kin.reaction_names.index("A")
    np.testing.assert_array_equal(col["A.Fy_j_N"], np.asarray(kin.reactions)[:, c, 1, 1])
    np.testing.assert_array_equal(col["A.Tz_i_Nm"], np.asarray(kin.reactions)[:, c, 0, 2])
    np.testing.assert_array_equal(col["motor.reaction_Nm"], np.asarray(kin.driver_reactions)[:, 0])
    assert len(header) == 1 + 9 * kin.q.shape[1] + 6 * len(kin.reaction_names) + len(kin.driver_names) + 1


def test_pandas_frame_and_missing_pandas(four_bar, monkeypatch):
    _, kin = four_bar
    pd = pytest.importorskip("pandas")
    frame = kin.to_pandas()
    assert isinstance(frame, pd.DataFrame) and len(frame) == len(kin.t)
    np.testing.assert_array_equal(frame["rocker.phi_rad"].to_numpy(), np.asarray(kin.q)[:, 2, 2])
    assert "motor.reaction_N_or_Nm" in frame.columns  # no model: the unit cannot be told
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        kin.to_pandas()


def test_batched_solution_asks_for_one_element(four_bar, tmp_path):
    _, kin = four_bar
    batch = jax.tree.map(lambda x: np.stack([x, x]), kin)
    with pytest.raises(ValueError, match="index one element"):
        batch.to_csv(tmp_path / "batch.csv")
    assert "(2,) batch" in repr(batch)


def test_failure_message_says_what_to_do_next():
    """The knee link bent at 1 rad/s from theta4 = pi/2 locks at the closed-form dead point;
    Newton fails at the first sample past it, and the message names that time and a next step."""
    from jaxmbd.models import knee_link as kl

    t_dead = kl.THETA4_EXTENDED - kl.dead_point("theta4", start=kl.THETA4_EXTENDED, direction=-1)
    t_fail = math.ceil(t_dead / 0.01) * 0.01
    with pytest.raises(jaxmbd.SimulationError, match=rf"did not converge at t = {t_fail:.6g} s.*What to do: .*jaxmbd\.singularity"):
        jaxmbd.kinematics(kl.knee_link(omega=1.0), 1.0, 0.01)
