"""Fit foot contact spheres to the measured GRF of one stance, predict the other foot's stance.

    python examples/fit_grf_contact.py [--data ../shared/datasets/opensim-subject01] [--out out/fit_grf_contact]

The foot motion of OpenSim's subject01 walk is prescribed from its IK (jaxmbd.fitting.problems.foot_contact);
heel, forefoot and toe spheres (jaxmbd GroundContact, Flores normal force, bristle friction; IK
filtered at 12 Hz; two starts, the lower training cost kept), and the delay of the foot's motion
behind the force plate (`foot_contact.fit_grf_delays`; `--delay S` fixes it), are fitted to the
right stance's vertical and anterior-posterior GRF and evaluated on the left stance. Writes
grf_train.png, grf_heldout.png (measured against predicted vertical and AP GRF and centre of
pressure), contact-fit.toml (the foot model with the fitted contacts) and fit.json, and prints
Pearson r and RMS (% body weight) per stance.
"""

import argparse
import json
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import jaxmbd  # noqa: E402
from jaxmbd.fitting.problems import foot_contact  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def plot_stance(stance, curve, report, title, path, names):
    """Vertical and AP GRF (N) and centre of pressure (m) measured against predicted, with the
    normal force of each contact `names` (PNG)."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    t = stance.time
    for ax, key, label in ((axes[0], "fy", "vertical"), (axes[1], "fx", "anterior-posterior")):
        ax.plot(t, getattr(stance, key), "k-", label="measured")
        ax.plot(t, curve[key], "r--", label="contact model")
        m = report["vertical" if key == "fy" else "ap"]
        ax.set_title(f"{title}: {label} GRF, r = {m['r']:.3f}, RMS = {m['rms_bw_pct']:.1f} % BW", fontsize=9)
        ax.set_ylabel("N")
    for k, name in enumerate(names):
        axes[0].plot(t, curve["normal"][:, k], ":", lw=1, label=name)
    axes[0].legend(fontsize=8)
    loaded = stance.fy > 0.2 * stance.body_weight
    axes[2].plot(t[loaded], stance.cop[loaded], "k-", label="measured")
    axes[2].plot(t[loaded], curve["cop"][loaded], "r--", label="contact model")
    axes[2].set_title(f"centre of pressure (fy > 20 % BW): RMS {100 * report['cop_rms_m']:.1f} cm", fontsize=9)
    axes[2].set_ylabel("x (m, lab)")
    axes[2].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "datasets", "opensim-subject01"))
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "fit_grf_contact"))
    parser.add_argument("--law", default=foot_contact.LAW, choices=("hunt-crossley", "lankarani-nikravesh", "flores"))
    parser.add_argument("--cutoff", type=float, default=foot_contact.CUTOFF, help="IK low-pass cutoff (Hz)")
    parser.add_argument("--shared-stiffness", action="store_true", help="one stiffness for all spheres")
    parser.add_argument("--train", default="r", choices=("r", "l"), help="foot whose stance is fitted")
    parser.add_argument("--delay", type=float, help="the foot's motion read DELAY s later than the force (default: fitted)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    held = "l" if args.train == "r" else "r"

    def stances(delay):
        trial = foot_contact.load_trial(args.data, cutoff=args.cutoff, delay=delay)
        return (trial[args.train][0], trial[held][0]) if trial[args.train] and trial[held] else None

    options = {"law": args.law, "shared_stiffness": args.shared_stiffness}
    if args.delay is None:
        delayed = foot_contact.fit_grf_delays(stances, **options)
    else:
        delayed = foot_contact.DelayedFit(foot_contact.fit_grf(*stances(args.delay), **options), args.delay, [])
    fit = delayed.fit
    for tag, stance in (("train", fit.train), ("heldout", fit.heldout)):
        name = f"{'training' if tag == 'train' else 'held-out'} stance ({stance.side})"
        plot_stance(stance, fit.curves[tag], fit.report[tag], name, os.path.join(args.out, f"grf_{tag}.png"), [c.name for c in foot_contact.contacts(fit.model)])
    with open(os.path.join(args.out, "contact-fit.toml"), "w") as fh:
        fh.write(jaxmbd.dump_model(fit.model, name="foot with contacts fitted to subject01 GRF"))
    summary = {"law": args.law, "cutoff_hz": args.cutoff, "kinematic_delay_s": delayed.delay, "delay_scan": delayed.scan, "report": fit.report, "values": fit.result.values, "status": fit.result.status, "iterations": len(fit.result.history)}
    with open(os.path.join(args.out, "fit.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    print(json.dumps(summary, indent=2))
    return fit


if __name__ == "__main__":
    main()
