"""Residual loads: fit the 7-body gait model's segment masses, centres of mass and inertias so that
the pelvis residuals of OpenSim's subject01 right stride fall (as RRA / AddBiomechanics do).

    python examples/fit_residuals.py [--data ../shared/datasets/opensim-subject01] [--out out/fit_residuals]

Priors are the .osim values (mass sd 10 %, inertia sd 20 %, centre-of-mass shift sd 10 % of the
joint-to-centre distance: values chosen here, the sources give none) and the weighed 72.6 kg is
held. Writes residuals.png (before / after), segments.png (change from the prior), the fit's
files (fit_result.json, parameters.csv, loss.png, correlation.png, checkpoint.json) and
residual_report.json, and prints the report (without its curves) as JSON.
"""

import argparse
import json
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from jaxmbd.fitting.problems import residual_loads

HERE = os.path.dirname(os.path.abspath(__file__))


def plot_residuals(report, path):
    curves = report["curves"]
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for ax, col, unit in zip(axes, residual_loads.COLUMNS, residual_loads.UNITS):
        s = report["residuals"][col]
        ax.plot(curves["time_s"], curves["before"][col], "k-", label=f"prior (RMS {s['before_rms']:.1f} {unit})")
        ax.plot(curves["time_s"], curves["after"][col], "r-", label=f"fitted (RMS {s['after_rms']:.1f} {unit})")
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_title(f"{col}: RMS {s['rms_change_percent']:+.0f} %, peak {s['peak_change_percent']:+.0f} %", fontsize=9)
        ax.set_ylabel(unit)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_segments(report, path):
    bodies = list(report["segments"])
    seg = report["segments"]
    x = np.arange(len(bodies))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for k, (key, label) in enumerate((("mass_change_percent", "mass"), ("inertia_change_percent", "inertia"), ("com_shift_percent_of_arm", "centre-of-mass shift (% of arm)"))):
        ax.bar(x + (k - 1) * 0.27, [seg[b][key] for b in bodies], 0.27, label=label)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xticks(x, bodies)
    ax.set_ylabel("change from prior (%)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "datasets", "opensim-subject01"))
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "fit_residuals"))
    parser.add_argument("--t0", type=float, default=0.618)
    parser.add_argument("--t1", type=float, default=1.853)
    parser.add_argument("--free", default=",".join(residual_loads.DEFAULT_FREE), help="comma-separated body.quantity or segment.quantity")
    parser.add_argument("--prior-weight", type=float, default=1.0)
    args = parser.parse_args(argv)
    d = args.data
    files = [os.path.join(d, f) for f in ("subject01_walk_IK.mot", "subject01_walk_grf.mot", "subject01.osim")]
    result, report = residual_loads.fit_residuals(*files, args.t0, args.t1, free=args.free.split(","), out=args.out, prior_weight=args.prior_weight)
    plot_residuals(report, os.path.join(args.out, "residuals.png"))
    plot_segments(report, os.path.join(args.out, "segments.png"))
    print(result.table())
    print(json.dumps({k: v for k, v in report.items() if k != "curves"}, indent=2))
    return report


if __name__ == "__main__":
    main()
