"""Design optimisation from sweep starts (jaxmbd.fitting.sweep.optimize): a slider-crank crank length
that minimises the motor's (smooth) torque peak under an active range-of-motion bound,
against a dense 1-D scan of the same smooth metrics; the smooth max against its bounds."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxmbd.fitting.sweep.optimize import (
    MetricBound,
    _problem,
    optimize_designs,
    smooth_max,
    write_optimized,
)
from jaxmbd.fitting.sweep import Analysis, Design, Metrics, Variable

import jaxmbd

PIN = "joints.crank-pin.points_i[0]"  # crank length = 0.05 m + pin
KIN = Analysis("kinematics", t1=1.0, dt=0.02)
# slider travel 2 x crank and the torque grows with the crank: the optimum has the range
# bound active (smooth range at p = 100 about 12 % below 2 x crank: pin ~ 0.109 m)
RANGE_MIN = 0.3


def test_smooth_max_lies_between_mean_and_max():
    x = jnp.asarray(np.random.default_rng(0).normal(size=200))
    for p in (5.0, 20.0, 80.0):
        s = float(smooth_max(x, p))
        assert float(jnp.mean(x)) < s <= float(jnp.max(x))
        assert float(jnp.max(x)) - s <= float(jnp.ptp(x)) * np.log(200) / p  # the documented bound
    assert float(jnp.max(x)) - float(smooth_max(x, 80.0)) < float(jnp.max(x)) - float(smooth_max(x, 5.0))


@pytest.mark.slow
def test_crank_length_minimising_torque_peak_with_active_range_bound(tmp_path):
    model = jaxmbd.models.slider_crank()
    design = Design([Variable(PIN, 0.0, 0.2, name="pin", unit="m")])
    bound = MetricBound("slider.x_range", min=RANGE_MIN)
    results = optimize_designs(model, design, KIN, "motor_reaction_peak", [[0.19], [0.02]], [bound])
    # dense scan of the same smooth objective and bound (5e-4 m apart around the optimum)
    f, _to_z, to_u = _problem(model, design, KIN, "motor_reaction_peak", (bound,), 100.0)
    pins = np.linspace(0.10, 0.12, 41)
    objective, g = jax.jit(jax.vmap(f))(jnp.stack([to_u([p]) for p in pins]))
    feasible = np.asarray(g[:, 0]) <= 0
    assert feasible.any() and not feasible.all()  # the bound is active inside the scan
    best = pins[feasible][np.argmin(np.asarray(objective)[feasible])]
    for r in results:  # from a feasible start above the optimum and an infeasible one below
        assert abs(r["z"][0] - best) <= 5e-4 + 1e-6, (r["z"], best)
        assert r["g"][0] <= 1e-4
    assert results[0]["objective"] < 0.5 * results[0]["objective_start"]
    assert results[1]["g"][0] <= 1e-4 < float(_problem(model, design, KIN, "motor_reaction_peak", (bound,), 100.0)[0](to_u([0.02]))[1][0])
    rows = write_optimized(tmp_path, model, design, KIN, Metrics(coordinate="slider.x"), [0, 1], results, [bound])
    table = read_table_optimized(tmp_path / "optimized.csv")
    assert np.all(table["constraints_met"] == "True") and np.all(table["status"] == "0")
    # the exact range holds too: the smooth range never exceeds it
    exact = table["slider.x_range"].astype(float)
    assert np.all(exact >= RANGE_MIN), exact
    assert len(rows) == 2


def read_table_optimized(path):
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}
