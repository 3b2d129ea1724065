"""Orthosis geometry: fit the seed-002 orthosis's hinge to the healthy knee's motion, then its spring to
the ball-screw force, along the measured stride of the embedded Cleveland State trial.

    python examples/fit_orthosis_geometry.py [--out out/fit_orthosis_geometry]

The healthy knee (crossed cruciate four-bar) and the orthosis (one hinge) are driven through the
same measured flexions (first right stride, marker-line knee angle as in
examples/seed002_orthosis_knee.py). At equal flexions the two tibiae differ by a translation, so
the tibia-path error is the same for every tibia point; it is fitted (Levenberg-Marquardt on the
jaxmbd kinematics) with two free sets, "pivot" (the hinge point, 2 parameters) and
"pivot+attachment" (hinge points on femur and tibia apart: the lower shell strapped with an
offset, 4 parameters), and reported with the seed's deviation measure (largest ankle distance
over the ankle's excursion; the 002 paper accepts 15 %). With the pivot+attachment hinge the
orthosis is then driven by its ball screw, and a rotational spring at the hinge (k, rest
flexion) and a linear spring along the screw (k, rest length) are each fitted to minimise the
RMS screw force (inverse dynamics; no ground reaction, gravity on, femur fixed).

Chosen where the paper is silent (all parameters of `jaxmbd.fitting.problems.orthosis_geometry` or the
seed's `OrthosisGeometry`): the hinge boxes +-6 cm, the spring start k = 0 at the stride's mean
flexion or screw length, the orthosis masses and slider-crank of `OrthosisGeometry`.

Writes tibia_path.png, deviation.png, screw_force.png, fit_report.json and one folder per fit
(FitResult files: parameters, loss and correlation plots); prints the report as JSON.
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

from jaxmbd.fitting.problems import orthosis_geometry as og
from jaxmbd.models import orthosis_knee as ok

HERE = os.path.dirname(os.path.abspath(__file__))


def study(out):
    """Both geometry fits and both spring fits; returns (report dict, arrays for the plots)."""
    t, theta = og.stride_flexion()
    report = {"stride_s": float(t[-1]), "flexion_range_deg": np.degrees([theta.min(), theta.max()]).tolist(), "geometry": {}, "spring": {}}
    ic = 1e3 * ok.instant_centre(ok.KNEE, theta)
    report["healthy_instant_centre_mm"] = {"x": [ic[:, 0].min(), ic[:, 0].max()], "y": [ic[:, 1].min(), ic[:, 1].max()]}
    motions, fits = {}, {}
    for which in og.GEOMETRY_SETS:
        result, params, numbers, motions[which] = og.fit_geometry(t, theta, which)
        result.write(os.path.join(out, "geometry_" + which.replace("+", "_")))
        report["geometry"][which], fits[which] = numbers, (params, result.z)
    forces = {}
    for spring in og.SPRINGS:
        result, _, numbers, forces[spring] = og.fit_spring(*fits["pivot+attachment"], t, theta, spring)
        result.write(os.path.join(out, f"spring_{spring}"))
        report["spring"][spring] = numbers
    return report, {"t": t, "theta": theta, "motions": motions, "forces": forces}


def plot(report, a, out):
    t, m = a["t"], a["motions"]
    ankle = lambda q: ok.tibia_point(q, ok.KNEE)
    fig, ax = plt.subplots(1, 2, figsize=(11, 5))
    healthy = ankle(m["pivot"]["healthy"])
    ax[0].plot(*healthy.T, "k-", lw=3, alpha=0.4, label="healthy knee")
    ax[0].plot(*ankle(m["pivot"]["before"]).T, "r--", label="orthosis, default hinge")
    for which, style in (("pivot", "b-"), ("pivot+attachment", "g:")):
        ax[0].plot(*ankle(m[which]["after"]).T, style, label=f"orthosis, fitted {which}")
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("x anterior (m)")
    ax[0].set_ylabel("y proximal (m)")
    ax[0].set_title("ankle path, femur frame", fontsize=9)
    ax[0].legend(fontsize=8)
    ic = 1e3 * ok.instant_centre(ok.KNEE, a["theta"])  # healthy knee: crossing of the cruciates
    circle = np.linspace(0.0, 2 * np.pi, 100)
    r = 1e3 * ok.KNEE.condyle_radius
    ax[1].plot(r * np.cos(circle), r * np.sin(circle), "0.7", label="femoral condyle")
    ax[1].plot(*ic.T, "k.", ms=3, label="healthy instant centre along the stride")
    ax[1].plot(*(1e3 * np.asarray(ok.ORTHOSIS.hinge)), "r+", ms=12, mew=2, label="default hinge")
    ax[1].plot(*report["geometry"]["pivot"]["hinge_femur_mm"], "bo", label="fitted pivot")
    g = report["geometry"]["pivot+attachment"]
    ax[1].plot(*g["hinge_femur_mm"], "gs", mfc="none", label="fitted pivot+attachment: on the femur")
    ax[1].plot(*g["hinge_tibia_mm"], "g^", mfc="none", label="... and on the tibia (at extension)")
    ax[1].set_aspect("equal")
    ax[1].set_xlabel("x anterior (mm)")
    ax[1].set_ylabel("y proximal (mm)")
    ax[1].set_title("hinge points and the healthy knee's instant centre", fontsize=9)
    ax[1].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "tibia_path.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, q, style in (
        ("default hinge", m["pivot"]["before"], "r--"),
        ("fitted pivot", m["pivot"]["after"], "b-"),
        ("fitted pivot+attachment", m["pivot+attachment"]["after"], "g:"),
    ):
        dev, distance = ok.motion_deviation(m["pivot"]["healthy"], q, ok.KNEE)
        ax.plot(t, 1e3 * distance, style, label=f"{label}: deviation {100 * dev:.2f} %")
    ax.set_xlabel("time from heel strike (s)")
    ax.set_ylabel("tibia position error (mm)")
    ax.set_title("orthosis vs healthy knee at equal flexion (paper accepts 15 %)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "deviation.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, a["forces"]["rotational"]["without"], "k-", label=f"no spring: RMS {report['spring']['rotational']['rms_force_N']['without']:.0f} N")
    for spring, style in (("rotational", "b-"), ("linear", "g--")):
        s = report["spring"][spring]
        ax.plot(t, a["forces"][spring]["with"], style, label=f"{spring} spring: RMS {s['rms_force_N']['with']:.0f} N")
    ax.set_xlabel("time from heel strike (s)")
    ax.set_ylabel("ball-screw force (N)")
    ax.set_title("screw force by inverse dynamics, fitted hinge", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "screw_force.png"), dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "fit_orthosis_geometry"))
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    report, arrays = study(args.out)
    plot(report, arrays, args.out)
    with open(os.path.join(args.out, "fit_report.json"), "w") as f:
        json.dump(report, f, indent=2)
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
