"""Inverse dynamics of OpenSim's subject01 walk with the 7-body sagittal model, against OpenSim.

    python examples/gait_inverse_dynamics.py [--data ../shared/datasets/opensim-subject01] [--out out/gait_id]

Writes gait7_ID.sto / .csv and PNG plots of the hip, knee and ankle moments (ours against
OpenSim's subject01_walk_ID.sto) over the right stride 0.618-1.853 s, and prints the Pearson r
and RMS difference per joint as JSON.
"""

import argparse
import json
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from jaxmbd import gait  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
JOINTS = ("hip_flexion", "knee_angle", "ankle_angle")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "datasets", "opensim-subject01"))
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "gait_inverse_dynamics"))
    parser.add_argument("--t0", type=float, default=0.618)
    parser.add_argument("--t1", type=float, default=1.853)
    parser.add_argument("--cutoff", type=float, default=6.0)
    parser.add_argument("--order", type=int, default=4, help="Butterworth order (3 reproduces OpenSim's ID closest)")
    parser.add_argument("--fixed-knee", action="store_true", help="revolute knee instead of OpenSim's moving knee centre")
    args = parser.parse_args(argv)
    d = args.data
    result = gait.inverse_dynamics_trial(
        os.path.join(d, "subject01_walk_IK.mot"), os.path.join(d, "subject01_walk_grf.mot"), os.path.join(d, "subject01.osim"),
        args.t0, args.t1, cutoff=args.cutoff, order=args.order, moving_knee=not args.fixed_knee,
    )  # fmt: skip
    ref_path = os.path.join(d, "subject01_walk_ID.sto")
    stats = gait.compare(result, ref_path)
    result.write(args.out)
    cols, data, _ = gait.read_table(ref_path)
    mask = (data[:, 0] >= args.t0 - 0.02) & (data[:, 0] <= args.t1 + 0.02)
    for side in ("r", "l"):
        fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
        for ax, joint in zip(axes, JOINTS):
            col = f"{joint}_{side}_moment"
            ax.plot(data[mask, 0], data[mask, cols.index(col)], "k-", label="OpenSim ID")
            ax.plot(result.time, result.moments[col], "r--", label="jaxmbd gait7")
            s = stats[col]
            ax.set_title(f"{col}: r = {s['r']:.4f}, RMS = {s['rms']:.2f} N m ({100 * s['rms_rel']:.1f} % of peak)", fontsize=9)
            ax.set_ylabel("N m")
        axes[0].legend()
        axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        fig.savefig(os.path.join(args.out, f"moments_{side}.png"), dpi=120)
        plt.close(fig)
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for ax, col in zip(axes, ("pelvis_tx_force", "pelvis_ty_force", "pelvis_tilt_moment")):
        ax.plot(data[mask, 0], data[mask, cols.index(col)], "k-", label="OpenSim ID")
        ax.plot(result.time, result.moments[col], "r--", label="jaxmbd gait7")
        s = stats[col]
        ax.set_title(f"{col}: r = {s['r']:.4f}, RMS = {s['rms']:.2f} ({100 * s['rms_rel']:.1f} % of peak)", fontsize=9)
        ax.set_ylabel("N m" if col.endswith("moment") else "N")
    axes[0].legend()
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "pelvis_residuals.png"), dpi=120)
    plt.close(fig)
    print(json.dumps(stats, indent=2))
    return stats


if __name__ == "__main__":
    main()
