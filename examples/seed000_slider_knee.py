"""Seed 000's slider-driven prosthetic knee: forward dynamics with Runge-Kutta-Gill (table 1).

    python examples/seed000_slider_knee.py [--out out/seed000_slider_knee]

The paper's 13-body mechanism is not dimensioned, so the model is `jaxmbd.models.slider_knee`'s
design of the same kind (thigh fixed, ball-screw stock on the housing driven by eq. 2, patella
link, shank; dimensions and masses are that module's choices). Table 1: g = 9.81 m/s^2,
omega = pi/3 rad/s, 0 <= t <= 12 s, Baumgarte alpha = 0.8, beta = 35, dt = 1e-3 s.

Writes fig2_slider_vs_knee.png (slider displacement against knee angle), fig3_slider_xy.png (X and
Y constraint forces of eq. 2 on the slider), fig4_slider_axis.png (the force along the slider axis
in the slider's frame), mechanism.png (postures) and prints the key numbers as JSON, with the
energy check: actuator work (integral of axial force times slider velocity) against the change
of kinetic plus gravitational energy.
"""

import argparse
import inspect
import json
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import cumulative_simpson  # noqa: E402

import jaxmbd  # noqa: E402
from jaxmbd.models import slider_knee as sk  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def body_point(q, body, point):
    """Global position (ns, 2) of a body-fixed point (m, from the centre of mass)."""
    phi = q[:, body, 2]
    c, s = np.cos(phi), np.sin(phi)
    return q[:, body, :2] + np.stack([c * point[0] - s * point[1], s * point[0] + c * point[1]], -1)


def segment(q, body, half_length):
    """End points (2, 2) of a body's axis, a rod of half length `half_length` (m), for q (1, nbody, 3)."""
    return np.concatenate([body_point(q, body, (-half_length, 0.0)), body_point(q, body, (half_length, 0.0))])


def draw_postures(q, times, t, path, p):
    """The mechanism at the given times: thigh, housing, stock, patella link, shank and its lever."""
    names = ("thigh_length", "housing_length", "stock_length", "link_length", "shank_length")
    half = {name: p[name] / 2 for name in names}
    fig, ax = plt.subplots(figsize=(5, 7))
    for k, time in enumerate(times):
        i = int(np.argmin(np.abs(t - time)))
        qi = q[i : i + 1]
        color = plt.cm.viridis(k / max(len(times) - 1, 1))
        knee = body_point(qi, sk.SHANK, (-half["shank_length"], 0.0))
        lever = body_point(qi, sk.SHANK, (-half["shank_length"] + p["lever"][0], p["lever"][1]))
        parts = [
            segment(qi, sk.THIGH, half["thigh_length"]),
            segment(qi, sk.HOUSING, half["housing_length"]),
            segment(qi, sk.STOCK, half["stock_length"]),
            segment(qi, sk.PATELLA, half["link_length"]),
            segment(qi, sk.SHANK, half["shank_length"]),
            np.concatenate([knee, lever]),
        ]
        for part, width in zip(parts, (2, 6, 3, 2, 2, 2)):
            ax.plot(part[:, 0], part[:, 1], "-", color=color, lw=width, solid_capstyle="round")
        ax.plot(*knee[0], "ko", ms=4)
        ax.plot([], [], "-", color=color, label=f"t = {t[i]:.1f} s, knee {np.degrees(sk.knee_angle(qi))[0]:.0f} deg")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("slider knee: thigh fixed, stock driven by eq. 2")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "seed000_slider_knee"))
    parser.add_argument("--t1", type=float, default=12.0, help="end time (s), table 1")
    parser.add_argument("--dt", type=float, default=1e-3, help="time step (s), table 1")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    params = {k: v.default for k, v in inspect.signature(sk.slider_knee_builder).parameters.items()}
    model = sk.slider_knee()  # the defaults: see jaxmbd/models/slider_knee.py
    sol = jaxmbd.simulate(model, args.t1, args.dt, solver=jaxmbd.Gill())
    t, q, qd = (np.asarray(x) for x in (sol.t, sol.q, sol.qd))
    knee = np.degrees(sk.knee_angle(q))
    stroke = sk.slider_displacement(q)
    travel = (stroke - stroke[0]) * 1e3  # mm from the hip end of the stroke
    drive = sol.reaction_names.index("drive")
    fx, fy = (np.asarray(sol.reactions[:, drive, 1, i]) for i in (0, 1))  # eq. 2's force on the stock, global
    axial, lateral = (np.asarray(sol.reactions_local[:, drive, 1, i]) for i in (0, 1))  # stock frame

    phi = q[:, sk.HOUSING, 2]
    velocity = np.sum((qd[:, sk.STOCK, :2] - qd[:, sk.HOUSING, :2]) * np.stack([np.cos(phi), np.sin(phi)], -1), -1)
    work = cumulative_simpson(axial * velocity, x=t, initial=0.0)
    e = jaxmbd.energy(model, sol)
    mechanical = np.asarray(e["kinetic"] + e["gravity"])
    change = mechanical - mechanical[0]

    figures = (
        ("fig2_slider_vs_knee.png", (6, 4.5), knee, [(travel, "b-", None)], "knee angle (deg)",
         "slider displacement (mm)", "Fig. 2: slider distance against knee angle"),
        ("fig3_slider_xy.png", (7, 4.5), t, [(fx, "r-", "X"), (fy, "b-", "Y")], "time (s)",
         "force on the slider (N)", "Fig. 3: X and Y constraint forces at the slider (eq. 2)"),
        ("fig4_slider_axis.png", (7, 4.5), t,
         [(axial, "k-", "along the slider axis (towards the knee)"), (lateral, "g--", "normal to the axis (guide force)")],
         "time (s)", "force in the slider frame (N)", "Fig. 4: slider axis force"),
    )
    for name, size, x, curves, xlabel, ylabel, title in figures:
        fig, ax = plt.subplots(figsize=size)
        for y, style, label in curves:
            ax.plot(x, y, style, label=label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        if len(curves) > 1:
            ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(os.path.join(args.out, name), dpi=120)
        plt.close(fig)

    draw_postures(q, (0.0, 1.0, 2.0, 3.0), t, os.path.join(args.out, "mechanism.png"), params)

    numbers = {
        "knee_angle_deg": [float(knee.min()), float(knee.max())],
        "slider_stroke_mm": float(np.ptp(travel)),
        "slider_force_x_N": [float(fx.min()), float(fx.max())],
        "slider_force_y_N": [float(fy.min()), float(fy.max())],
        "slider_axis_force_N": [float(axial.min()), float(axial.max())],
        "guide_normal_force_N": [float(lateral.min()), float(lateral.max())],
        "actuator_work_end_J": float(work[-1]),
        "mechanical_energy_change_end_J": float(change[-1]),
        "max_work_minus_energy_change_J": float(np.max(np.abs(work - change))),
        "peak_mechanical_energy_change_J": float(np.max(np.abs(change))),
        "max_constraint_violation": jaxmbd.max_constraint_violation(sol),
    }
    print(json.dumps(numbers, indent=2))
    return numbers


if __name__ == "__main__":
    main()
