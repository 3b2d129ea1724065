"""Sweep plots (jaxmbd.fitting.sweep.plots): the Pareto front against a brute-force O(n^2)
dominance check, and every figure written from a small slider-crank sweep through the CLI."""

import argparse
import textwrap

import numpy as np
import pytest
from jaxmbd.fitting.sweep import cli as sweep_cli
from jaxmbd.fitting.sweep.plots import best_designs, pareto_front

from jaxmbd import ModelError


def brute_force_front(v, senses):
    """Row i is on the front unless some row j is no worse in every column and better in one."""
    w = np.asarray(v, float) * np.array([1.0 if s == "min" else -1.0 for s in senses])
    out = []
    for i in range(len(w)):
        if not np.all(np.isfinite(w[i])):
            out.append(False)
            continue
        dominated = any(np.all(np.isfinite(w[j])) and np.all(w[j] <= w[i]) and np.any(w[j] < w[i]) for j in range(len(w)))
        out.append(not dominated)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_pareto_front_equals_brute_force_dominance(seed):
    rng = np.random.default_rng(seed)
    n = 300
    senses = [("min", "min"), ("min", "max"), ("max", "max")][seed % 3]
    v = rng.normal(size=(n, 2)) if seed < 3 else rng.integers(0, 12, size=(n, 2)).astype(float)  # ties
    v[rng.choice(n, 5, replace=False), rng.integers(0, 2)] = np.nan
    front = pareto_front(v, senses)
    np.testing.assert_array_equal(front, brute_force_front(v, senses))
    assert 0 < front.sum() < n
    v3 = rng.integers(0, 6, size=(80, 3)).astype(float)  # three metrics: the pairwise path
    np.testing.assert_array_equal(pareto_front(v3, ["min", "max", "min"]), brute_force_front(v3, ["min", "max", "min"]))


def test_pareto_front_rejects_bad_senses():
    with pytest.raises(ModelError, match="senses"):
        pareto_front(np.zeros((3, 2)), ["min", "low"])


def test_best_designs_skip_failed():
    table = {"status": np.array([0, 1, 0, 0]), "m": np.array([3.0, 0.5, 1.0, 2.0])}
    np.testing.assert_array_equal(best_designs(table, "m", "min", 2), [2, 3])
    np.testing.assert_array_equal(best_designs(table, "m", "max", 1), [0])


@pytest.mark.slow
def test_cli_sweep_writes_every_plot_and_plots_only_redraws(tmp_path):
    """Crank pin x rod length grid with failed (locking) designs: map, Pareto, parallel and the
    best designs' motions are written; --plots-only redraws them without re-running."""
    config = tmp_path / "crank-sweep.toml"
    config.write_text(textwrap.dedent("""
        model = "slider-crank"
        chunk = 16
        [analysis]
        type = "kinematics"
        t1 = 1.0
        dt = 0.05
        [[design]]
        path = "joints.crank-pin.points_i[0]"
        name = "pin"
        unit = "m"
        min = 0.0
        max = 0.3
        n = 4
        [[design]]
        path = "joints.wrist-pin.points_j[0]"
        name = "wrist"
        unit = "m"
        min = 0.0
        max = 0.1
        n = 3
        [metrics]
        coordinate = "slider.x"
        joints = false
        [plots]
        map = ["pin", "wrist"]
        map_metrics = ["motor_reaction_peak"]
        pareto = ["motor_reaction_peak", "slider.x_range"]
        pareto_senses = ["min", "max"]
        best_metric = "motor_reaction_peak"
        best_k = 2
        best_coordinate = "slider.x"
    """))
    parser = argparse.ArgumentParser()
    sweep_cli.add_parser(parser.add_subparsers())
    out = tmp_path / "o"
    args = parser.parse_args(["sweep", str(config), "--out", str(out), "--no-progress"])
    args.run(args)
    names = ["map_motor_reaction_peak.png", "pareto.png", "parallel.png", "best_motions.png"]
    for name in names:
        assert (out / name).stat().st_size > 5000, name
        (out / name).unlink()
    table = (out / "sweep.csv").read_text()
    args = parser.parse_args(["sweep", str(config), "--out", str(out), "--plots-only"])
    args.run(args)
    assert all((out / name).is_file() for name in names)
    assert (out / "sweep.csv").read_text() == table
