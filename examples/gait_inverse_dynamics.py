"""Inverse dynamics of OpenSim's subject01 walk on the sagittal model of its .osim, against OpenSim.

    python examples/gait_inverse_dynamics.py [--data ../shared/datasets/opensim-subject01] [--out out/gait_id]

Runs `jaxmbd.biomech.opensim_inverse_dynamics` on the IK, the ground reactions with their
ExternalLoads file and the model, as OpenSim's InverseDynamicsTool does (6 Hz coordinate
filter), over the right stride 0.618-1.853 s; writes inverse_dynamics.sto / .csv and PNG plots
of the hip, knee and ankle moments and the pelvis residuals (ours against OpenSim's
subject01_walk_ID.sto), and prints the Pearson r and RMS difference per column as JSON.
"""

import argparse
import json
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from jaxmbd.biomech import opensim_inverse_dynamics  # noqa: E402
from jaxmbd.datasets import read_storage  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
PANELS = {
    "moments_r": ("hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"),
    "moments_l": ("hip_flexion_l_moment", "knee_angle_l_moment", "ankle_angle_l_moment"),
    "pelvis_residuals": ("pelvis_tx_force", "pelvis_ty_force", "pelvis_tilt_moment"),
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "datasets", "opensim-subject01"))
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "gait_inverse_dynamics"))
    parser.add_argument("--t0", type=float, default=0.618)
    parser.add_argument("--t1", type=float, default=1.853)
    parser.add_argument("--cutoff", type=float, default=6.0)
    args = parser.parse_args(argv)
    d = lambda name: os.path.join(args.data, name)
    result = opensim_inverse_dynamics(d("subject01.osim"), d("subject01_walk_IK.mot"), external_loads=d("subject01_walk_grf.xml"),
                                      t0=args.t0, t1=args.t1, cutoff=args.cutoff)  # fmt: skip
    stats = result.compare(d("subject01_walk_ID.sto"))
    result.write(args.out)
    ref = read_storage(d("subject01_walk_ID.sto"))
    mask = (ref.time >= result.time[0]) & (ref.time <= result.time[-1])
    for name, columns in PANELS.items():
        fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
        for ax, col in zip(axes, columns):
            ax.plot(ref.time[mask], ref.column(col)[mask], "k-", label="OpenSim ID")
            ax.plot(result.time, result.column(col), "r--", label="jaxmbd")
            s = stats[col]
            ax.set_title(f"{col}: r = {s['r']:.5f}, RMS = {s['rms']:.3g} ({100 * s['rms_rel']:.3f} % of peak)", fontsize=9)
            ax.set_ylabel("N m" if col.endswith("moment") else "N")
        axes[0].legend()
        axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        fig.savefig(os.path.join(args.out, f"{name}.png"), dpi=120)
        plt.close(fig)
    print(json.dumps(stats, indent=2))
    return stats


if __name__ == "__main__":
    main()
