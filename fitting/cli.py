"""`jaxmbd fit`: parameter identification from the command line.

With no arguments it fits the swing knee (`problems.knee_swing_models`, the model class chosen from
the training swings by `problems.knee_swing_selection`) on the embedded Cleveland State trial: training swing 7.986-8.404 s, held-out swing 9.173-9.592 s of the
right leg, then every swing held out in turn (`leave_one_swing_out` in the report). Output folder
(`--out`, default ./fit-output): fit_report.json (error figures with their units, the fitted
parameters, identifiability warnings, timings), fit_result.json, parameters.csv, history.csv,
swing_fit.png, loss.png, correlation.png, checkpoint.json (the one-file checkpoint, see
`jaxmbd.fitting.optimize`) and fit_config.json (what `--resume` repeats), each written atomically.
`--resume` continues every fit of the run from its own checkpoint (select-<class>/, fold-<i>/ and
ablation-<k>/ of the swing problem, start-<i>/ of the contact and joint problems) and runs one killed
before its first checkpoint again from the start.

`jaxmbd fit --problem contact` fits heel, forefoot and toe contact spheres of a foot with
prescribed motion to the ground reaction of one stance and reports on another
(`problems.foot_contact`): by default the embedded CSU trial, trained on the stance 8.404-9.173 s
and held out on 7.20-7.986 s; with OpenSim files, trained on the `--side` foot (default r) and held
out on the other foot. It writes grf_fit.png and contact-fit.toml (the fitted foot as a model
file) beside the report, and one checkpoint folder per start (start-0, start-1).

`jaxmbd fit --problem joint` fits the swing knee and the foot contacts with one parameter vector
to one stride's knee angles and ground reactions and reports on another (`problems.joint_gait`):
joint_fit.png in place of the swing figures, checkpoints in start-<i>/ (one per contact start).
With `--stance momentum` (OpenSim trials) the stance's ground reaction is the whole-body momentum
balance instead (`problems.joint_momentum`), coupled to the swing through the shank and foot masses.

`jaxmbd fit CONFIG.toml` runs the fit a TOML file describes instead (`fit_config`, `config_fit`;
docs/fitting.md): the same files, with fit_windows.png (measured against fitted, per target and
window) in place of the swing figures and fit_config.json naming the config file.
"""

import dataclasses
import functools
import json
import pathlib
import time
from typing import Any

import numpy as np

from jaxmbd import ConfigurationError
from jaxmbd.biomech.cli import yes_no
from jaxmbd.files import write_atomic


DEFAULT_OUT = "fit-output"
CONFIG = "fit_config.json"
REPORT = "fit_report.json"
DEFAULT_MAX_ITER = 60
#: The contact problem's default (each of its two starts converges within it on the CSU and subject01 trials).
CONTACT_MAX_ITER = 150


def add_parser(commands):
    fit = commands.add_parser(
        "fit", help="identify model parameters from gait data (default: swing knee on the embedded trial)",
        description="Fit model parameters to gait data. With no options: the swing-phase knee on the "
        "embedded Cleveland State trial, trained on one swing and tested on another.",
    )
    fit.add_argument("config", nargs="?", metavar="CONFIG.toml", help="a fit described by a TOML file: model, inputs, targets, "
                     "parameters, windows (see docs/fitting.md); the built-in problems' options do not apply")  # fmt: skip
    fit.add_argument("--problem", choices=("swing", "residual", "contact", "joint"), default="swing",
                     help="swing: knee swing by forward simulation (default); residual: segment parameters from the "
                     "pelvis residual loads of a stride (OpenSim data); contact: foot contact spheres fitted to the "
                     "ground reaction of one stance, tested on another (CSU or OpenSim data); joint: the swing knee and "
                     "the foot contacts with one parameter vector, on the knee angles and ground reactions of one stride, "
                     "reported on another")
    fit.add_argument("--trial", default="csu", metavar="TRIAL",
                     help="csu (embedded Cleveland State trial, default), a CSU-format file, or opensim-subject01 "
                     "(registry name; set JAXMBD_DATA_MIRROR for an offline copy)")
    fit.add_argument("--ik", metavar="FILE.mot", help="OpenSim IK coordinates (instead of --trial)")
    fit.add_argument("--grf", metavar="FILE.mot", help="OpenSim ground reactions (residual problem; swing problem: where the "
                     "swings are, else they are found from the foot kinematics)")  # fmt: skip
    fit.add_argument("--model", metavar="FILE.osim", help="OpenSim model with the segment parameters (any XML generation)")
    fit.add_argument("--setup", metavar="SETUP.xml", help="an OpenSim InverseDynamicsTool setup naming the model, coordinates and "
                     "loads (paths relative to its folder)")  # fmt: skip
    fit.add_argument("--in-degrees", type=yes_no, metavar="yes|no", help="the coordinates' angle unit, when the file does not say")
    fit.add_argument("--mass", type=float, metavar="KG", help="body mass: CSU trials (default 67.2 kg); OpenSim trials scale the "
                     "model's segments to it")  # fmt: skip
    fit.add_argument("--side", choices=("l", "r"), help="leg of an OpenSim trial (swing problem; default l); contact problem: "
                     "the foot trained on (default r), the other one is held out")  # fmt: skip
    fit.add_argument("--train", nargs=2, type=float, metavar=("T0", "T1"),
                     help="training swing: toe-off, heel strike (s); residual problem: the stride analysed; contact problem: "
                     "the training stance, heel strike and toe-off (s)")  # fmt: skip
    fit.add_argument("--heldout", nargs=2, type=float, metavar=("T0", "T1"), help="held-out swing (s); contact problem: held-out stance")
    fit.add_argument("--t0", type=float, metavar="T0", help="swings are looked for from this time (s) on")
    fit.add_argument("--t1", type=float, metavar="T1", help="swings are looked for up to this time (s)")
    fit.add_argument("--free", metavar="NAMES", help="comma-separated free parameters (default: all of the problem's)")
    fit.add_argument("--swing-model", choices=("auto", "passive", "linear"),
                     help="swing: auto (swing problem's default): the class whose fit to the first part of each training swing "
                     "forecasts the rest best, chosen again in every leave-one-swing-out fold; passive (joint problem's default): "
                     "linear spring-damper, double-exponential joint limits and the rest angle moved by the thigh and ankle angles "
                     "(Riener and Edrich 1999); linear: the spring-damper alone")
    fit.add_argument("--ablation", action="store_true", dest="swing_ablation", help="swing: also cross-validate each model term in turn (slow: one "
                     "compilation per term)")  # fmt: skip
    fit.add_argument("--offset-torque", action="store_true", help="swing: fit a constant knee torque instead of the rest angle "
                     "(one training swing, no cross-validation)")  # fmt: skip
    fit.add_argument("--friction", choices=("bristle", "tanh"), help="contact and joint problems: the contacts' friction law, "
                     "bristle (Dahl, one tangential stiffness for all contacts; default) or tanh (smooth Coulomb, one smoothing velocity)")  # fmt: skip
    fit.add_argument("--delay", type=float, metavar="SECONDS", help="contact and joint problems: the foot's motion read SECONDS "
                     "later than the force plate, fixed (default: fitted on the training stance by the contact fit, see "
                     "docs/contact-fitting.md; 0: as recorded)")  # fmt: skip
    fit.add_argument("--stance", choices=("contact", "momentum"), help="joint problem: the stance's ground reaction from contact "
                     "spheres on the foot (default) or from the whole-body momentum balance shared by kinematic gait events (OpenSim "
                     "trials; couples the two signals through the shank and foot masses)")  # fmt: skip
    fit.add_argument("--optimizer", choices=("lm", "adam", "lbfgs"), default="lm",
                     help="lm: Levenberg-Marquardt (default); adam or lbfgs (optax) on the same loss")
    fit.add_argument("--max-iter", type=int, metavar="N", help=f"iterations (default {DEFAULT_MAX_ITER}, contact problem {CONTACT_MAX_ITER} per start; CONFIG.toml: its "
                     "[optimizer] max_iter)")  # fmt: skip
    fit.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default ./{DEFAULT_OUT})")
    fit.add_argument("--resume", metavar="DIR", help="continue the interrupted fit in DIR with its saved options")
    fit.add_argument("--no-progress", action="store_true", help="no progress bar")
    fit.set_defaults(run=run)
    return fit


OPTIONS = ("problem", "trial", "ik", "grf", "model", "setup", "in_degrees", "mass", "side", "train", "heldout", "t0", "t1", "free",
           "swing_model", "swing_ablation", "offset_torque", "friction", "stance", "optimizer", "max_iter", "delay")  # fmt: skip
#: Options added since fit_config.json was first written, with the value an older folder resumes with.
ADDED_OPTIONS = {"friction": None, "stance": None, "delay": 0.0}
#: What fit_config.json holds for a fit from a config file.
CONFIG_OPTIONS = ("config", "max_iter")
#: The built-in problems' option values when not given (all others: None).
BUILT_IN_DEFAULTS = {"problem": "swing", "trial": "csu", "swing_ablation": False, "offset_torque": False, "optimizer": "lm"}
#: The swing model class of each problem when --swing-model is not given.
SWING_MODEL = {"swing": "auto", "joint": "passive"}


def run(args):
    from jaxmbd.biomech.cli import use_compilation_cache

    from .optimize import check_checkpoint

    given = args.config
    if args.resume:
        out = pathlib.Path(args.resume)
        saved = _saved_options(out / CONFIG)
        if given and pathlib.Path(given).resolve() != pathlib.Path(saved.get("config") or "").resolve():
            raise ConfigurationError(f"{out / CONFIG}: --resume continues the fit of {saved.get('config') or 'a built-in problem'}, "
                                     f"not {given}; fit {given} with --out")  # fmt: skip
        args.config = None
        for k, v in saved.items():
            setattr(args, k, v)
        # killed before the first checkpoint: start again (the contact problem: per start)
        found = checkpoints(out)
        for path in found:  # a corrupt one fails now, not after minutes of compiling what comes before it
            check_checkpoint(path)
        args.resume = bool(found)
    else:
        out = pathlib.Path(args.out)
    config = _load_config(args)
    if not args.resume:
        out.mkdir(parents=True, exist_ok=True)
        for old in checkpoints(out):  # an earlier fit's: gone before its options are replaced
            old.unlink()
        if config is None:
            default = CONTACT_MAX_ITER if args.problem == "contact" else DEFAULT_MAX_ITER
            args.max_iter = default if args.max_iter is None else args.max_iter
        keys = OPTIONS if config is None else CONFIG_OPTIONS
        write_atomic(out / CONFIG, json.dumps({k: getattr(args, k) for k in keys}, indent=2) + "\n")
    use_compilation_cache()  # a later fit of the same structure loads its compiled programs
    started = time.perf_counter()
    if config is None and args.friction is not None and args.problem not in ("contact", "joint"):
        raise ConfigurationError(f"--friction applies to the contact and joint problems, not to the {args.problem} problem")
    if config is None and args.delay is not None and args.problem not in ("contact", "joint"):
        raise ConfigurationError(f"--delay applies to the contact and joint problems, not to the {args.problem} problem")
    if config is None and args.stance is not None and args.problem != "joint":
        raise ConfigurationError(f"--stance applies to the joint problem, not to the {args.problem} problem")
    if config is not None:
        report = _from_config(args, config, out)
    elif args.problem == "swing":
        report = _swing(args, out)
    elif args.problem == "contact":
        report = _contact(args, out)
    elif args.problem == "joint":
        report = _joint(args, out)
    else:
        report = _residual(args, out)
    report["wall_time_s"] = time.perf_counter() - started
    write_atomic(out / REPORT, json.dumps(report, indent=2, default=_json_default) + "\n")
    print(f"wrote {out / REPORT} ({report['wall_time_s']:.1f} s)")


#: The folders in which a built-in problem keeps the checkpoints of its fits besides the main one:
#: contact starts, swing class candidates, leave-one-swing-out folds, ablation classes.
CHECKPOINT_FOLDERS = ("start-", "select-", "fold-", "ablation-", "delay")


def checkpoints(out: pathlib.Path) -> list[pathlib.Path]:
    """The checkpoint files of a fit in `out`: its own and those in `CHECKPOINT_FOLDERS`, nested."""
    from .optimize import CHECKPOINT

    found = [out / CHECKPOINT] if (out / CHECKPOINT).is_file() else []
    for path in sorted(out.rglob(CHECKPOINT)):
        parts = path.relative_to(out).parts[:-1]
        if parts and all(part.startswith(CHECKPOINT_FOLDERS) for part in parts):
            found.append(path)
    return found


def _saved_options(path: pathlib.Path) -> dict:
    """The options of the fit to resume, from its fit_config.json."""
    if not path.is_file():
        raise OSError(f"{path}: no fit to resume (fit_config.json missing)")
    try:
        saved = json.loads(path.read_bytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigurationError(f"{path}: not a readable fit configuration ({e}); fit again with --out") from None
    if isinstance(saved, dict) and set(OPTIONS) - set(ADDED_OPTIONS) <= set(saved) <= set(OPTIONS):  # saved before some options existed
        saved = {**ADDED_OPTIONS, **saved}
    if not isinstance(saved, dict) or set(saved) not in (set(OPTIONS), set(CONFIG_OPTIONS)):
        have = set(saved) if isinstance(saved, dict) else set()
        raise ConfigurationError(f"{path}: not a fit configuration of this jaxmbd (missing {sorted(set(OPTIONS) - have)}, "
                         f"unknown {sorted(have - set(OPTIONS))}); fit again with --out")  # fmt: skip
    return saved


def _load_config(args):
    """The `FitConfig` of `jaxmbd fit CONFIG.toml` (None for a built-in problem), read and
    checked before anything is written or compiled; the built-in problems' options are refused."""
    if not args.config:
        return None
    from .fit_config import load_fit_config

    built_in = [k for k in OPTIONS if k != "max_iter" and getattr(args, k) != BUILT_IN_DEFAULTS.get(k)]
    if built_in:
        raise ConfigurationError(f"{args.config}: a fit from a config file takes --out, --resume, --no-progress and --max-iter, "
                                 f"not --{built_in[0].replace('_', '-')} (the config says what to fit)")  # fmt: skip
    args.config = str(pathlib.Path(args.config).resolve())
    return load_fit_config(args.config)


def _from_config(args, config, out):
    from .config_fit import ConfigFit, evaluate, plot_windows

    fit = ConfigFit(config)
    result = fit.run(out=out, resume=bool(args.resume), progress=not args.no_progress, max_iter=args.max_iter)
    result.write(out)
    figures, curves = evaluate(fit, result)
    plot_windows(curves, out / "fit_windows.png")
    _print_table(result)
    for name, entry in figures["targets"].items():
        print(f"{name}: " + ", ".join(f"{k} {v:.4g}" for k, v in entry.items() if "rmse" in k))
    for w in figures["warnings"]:
        if w not in result.identifiability:
            print(f"warning: {w}")
    return {"problem": "config", "config_file": args.config, "analysis": config.analysis, "initial": config.initial, **figures,
            "config": config.config, "fit": result.to_dict()}  # fmt: skip


def _json_default(value):
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _opensim_files(args):
    if args.setup:
        from jaxmbd.datasets import read_external_loads_file, read_inverse_dynamics_setup

        spec = read_inverse_dynamics_setup(args.setup)
        grf = args.grf or (read_external_loads_file(spec.external_loads_file).datafile if spec.external_loads_file else None)
        ik, osim = args.ik or spec.coordinates_file, args.model or spec.model_file
        if ik is None or osim is None:
            missing = " and ".join(m for m, v in (("coordinates_file (or --ik)", ik), ("model_file (or --model)", osim)) if v is None)
            raise ConfigurationError(f"--setup {args.setup}: the setup names no {missing}, which the {args.problem} problem needs")
        return ik, grf, osim
    if args.ik:
        if args.model is None:
            raise ConfigurationError(f"--ik {args.ik}: the {args.problem} problem needs the OpenSim model too (--model)")
        return args.ik, args.grf, args.model
    if args.trial != "opensim-subject01":
        raise ConfigurationError(f"--trial {args.trial}: the {args.problem} problem needs OpenSim files (--ik/--model) or --trial opensim-subject01")
    from jaxmbd.datasets import fetch

    folder = fetch("opensim-subject01")
    return str(folder / "subject01_walk_IK.mot"), str(folder / "subject01_walk_grf.mot"), str(folder / "subject01.osim")


def _grf_files(args):
    """(ik, grf, osim, external_loads) of an OpenSim trial for a problem that needs its ground
    reactions; the ExternalLoads file is the setup's, when there is one."""
    ik, grf, osim = _opensim_files(args)
    if grf is None:
        raise ConfigurationError(f"--ik {ik}: the {args.problem} problem needs the ground reactions too (--grf)")
    if not args.setup:
        return ik, grf, osim, None
    from jaxmbd.datasets import read_inverse_dynamics_setup

    return ik, grf, osim, read_inverse_dynamics_setup(args.setup).external_loads_file


def _swing(args, out):
    from jaxmbd.biomech import csu_leg

    from .problems import knee_swing, knee_swing_data, knee_swing_models

    if bool(args.train) != bool(args.heldout):
        raise ConfigurationError("give both --train and --heldout, or neither (the swings are then found in the trial)")
    given = [tuple(args.train), tuple(args.heldout)] if args.train else None
    if args.ik or args.setup or args.trial == "opensim-subject01":
        ik, grf, osim = _opensim_files(args)
        trial = knee_swing_data.opensim_trial(ik, osim, args.side or "l", in_degrees=args.in_degrees, mass=args.mass)
        found, how = (given, "--train and --heldout") if given else knee_swing_data.opensim_swing_windows(trial, grf)
        found = _within(found, args)
        if len(found) < 2:
            raise ValueError(f"{ik}: {len(found)} complete {trial.leg.side} swing(s) found from the {how}; the fit needs two "
                             "(give --train and --heldout, or another --side)")  # fmt: skip
        swings = knee_swing_data.opensim_swings(trial, found)
        notes = list(trial.warnings)
    else:
        _csu_options(args)
        data = None if args.trial == "csu" else args.trial
        mass = _csu_mass(args)
        if args.mass is not None and not args.mass > 0:
            raise ConfigurationError(f"--mass must be positive, got {args.mass}")
        csu = csu_leg.load_trial(data)
        found, how = (given, "--train and --heldout") if given else (knee_swing_data.csu_swing_windows(csu), "force plate above 20 N")
        found = _within(found, args)
        if len(found) < 2:
            raise ValueError(f"{csu.source}: {len(found)} complete swing(s) found from the {how}; the fit needs two")
        swings = knee_swing_data.csu_swings(csu, found, mass=mass)
        notes = []
    free = None if not args.free else [f.strip() for f in args.free.split(",") if f.strip()]
    if args.offset_torque or args.optimizer != "lm":
        used = found[:2]
        train, heldout = swings[:2]
        fit = knee_swing.fit_swing(train, heldout, free=free, offset_torque=args.offset_torque, optimizer=args.optimizer,
                              max_iter=args.max_iter, out=out, resume=bool(args.resume), progress=not args.no_progress)
        model_class, extra = "linear, one training swing", {}
    else:
        used = found
        fit, extra = _cross_validated(args, swings, free, out)
        train, heldout, model_class = fit.train, fit.heldout, extra["model_selection"]["chosen"]
    result = fit.result
    result.write(out)
    knee_swing.plot_swings(fit, out / "swing_fit.png")
    _print_table(result)
    r = fit.report
    print(f"training swing {train.time[0]:.3f}-{train.time[-1]:.3f} s: knee RMSE {r['train_rmse_deg']:.2f} deg")
    print(f"held-out swing {heldout.time[0]:.3f}-{heldout.time[-1]:.3f} s: knee RMSE {r['heldout_rmse_deg']:.2f} deg, "
          f"largest error {r['heldout_max_error_deg']:.2f} deg, heel strike {r['heldout_heel_strike_error_deg']:.2f} deg")
    print(f"baselines on the held-out swing: unfitted pendulum {r['pendulum_heldout_rmse_deg']:.2f} deg, "
          f"replay of the training swing {r['replay_heldout_rmse_deg']:.2f} deg")
    for cv in [extra.get("leave_one_swing_out")] + extra.get("ablation", []):
        if cv:
            print(f"leave-one-swing-out, {cv['model_class']}: held-out RMSE {cv['mean_heldout_rmse_deg']:.2f} deg (mean of "
                  f"{len(cv['folds'])} swings), replay of the nearest training swing {cv['mean_replay_rmse_deg']:.2f} deg")
    terms = knee_swing_models.MODEL_CLASSES[model_class].describe() if model_class in knee_swing_models.MODEL_CLASSES else "linear spring-damper"
    selection = extra.get("model_selection")
    if selection:
        print(f"model class: {selection['chosen']} ({selection['why']})")
    named = f"{model_class} (chosen by {selection['rule_name']})" if selection and selection["rule_name"] != model_class else model_class
    return {
        "problem": "swing",
        "model_class": f"{named}: thigh motion prescribed; shank and foot swing about the knee under gravity; {terms}",
        "signals": "measured knee flexion (rad) of the training swings as the target; measured hip centre, thigh angle and "
        "ankle angle of each swing as inputs; its knee angle and rate at toe-off as its initial state",
        "train": {"source": train.label, "t0_s": float(train.time[0]), "t1_s": float(train.time[-1])},
        "heldout": {"source": heldout.label, "t0_s": float(heldout.time[0]), "t1_s": float(heldout.time[-1])},
        "swings": {"found_by": how, "found_s": [list(w) for w in found], "used_s": [list(w) for w in used]},
        "warnings": notes + knee_swing_data.plausibility((train, heldout), r["pendulum_heldout_rmse_deg"]),
        **r,
        **extra,
        "fit": result.to_dict(),
    }


def _cross_validated(args, swings, free, out):
    """The fit of the chosen model class on all swings but the held-out one (the second found,
    or --heldout), its leave-one-swing-out figures over all swings and, with --ablation, those of
    each term in turn."""
    from .problems import knee_swing, knee_swing_models, knee_swing_selection

    swings = knee_swing_models.padded(swings)
    name = args.swing_model or SWING_MODEL["swing"]
    model_class = knee_swing_selection.AutoClass() if name == "auto" else knee_swing_models.MODEL_CLASSES[name]
    held = 1
    train = [s for i, s in enumerate(swings) if i != held]
    nsamples = max(len(s.time) for s in swings)
    fitter = functools.partial(knee_swing_models.fit_swings, model_class=model_class) if isinstance(model_class, knee_swing_models.SwingModelClass) else model_class.fit
    main = fitter(train, free=free, max_iter=args.max_iter, out=out, resume=bool(args.resume), progress=not args.no_progress, nsamples=nsamples)
    report, curves = knee_swing_models.main_figures(main, swings[held])
    cv = knee_swing_models.leave_one_out(swings, model_class, free=free, max_iter=args.max_iter, done={held: main}, out=out, resume=bool(args.resume))
    extra: dict[str, Any] = {"leave_one_swing_out": cv, "model_selection": knee_swing_selection.summary(name, main, cv)}
    if args.swing_ablation:
        extra["ablation"] = knee_swing_models.ablation(swings, max_iter=args.max_iter, out=out, resume=bool(args.resume))
    fit = knee_swing.SwingFit(main.result, main.params, swings[0] if held else swings[1], swings[held], curves, report)
    return fit, extra


def _csu_mass(args) -> float:
    """--mass (kg), else the mass of the embedded CSU trial's subject."""
    from jaxmbd.biomech import csu_leg

    return csu_leg.MASS if args.mass is None else args.mass


def _csu_options(args):
    """Refuse the OpenSim options that a CSU trial would silently ignore."""
    if args.side == "l":
        raise ConfigurationError("--side l: a CSU trial has the right leg only (its markers and force plate are of that leg)")
    for option in ("grf", "model", "in_degrees"):
        if getattr(args, option) is not None:
            raise ConfigurationError(f"--{option.replace('_', '-')} applies to OpenSim trials (with --ik or --setup), not to the CSU "
                                     f"trial {args.trial}, whose one file holds markers (m) and force plate")  # fmt: skip


def _within(windows, args):
    """The swings inside --t0/--t1 (all of them without those options)."""
    t0 = -np.inf if args.t0 is None else args.t0
    t1 = np.inf if args.t1 is None else args.t1
    return [w for w in windows if w[0] >= t0 and w[1] <= t1]


#: Options of the other built-in problems, refused by the contact problem when given.
NOT_CONTACT = ("swing_model", "swing_ablation", "offset_torque", "optimizer", "t0", "t1")
#: A stance given by --train / --heldout matches a found one whose heel strike and toe-off lie this close (s).
STANCE_TOLERANCE = 0.05


def _contact(args, out):
    from .problems import foot_contact

    given = [k for k in NOT_CONTACT if getattr(args, k) != BUILT_IN_DEFAULTS.get(k)]
    if given:
        raise ConfigurationError(f"--problem contact does not take --{given[0].replace('_', '-').replace('swing-ablation', 'ablation')} "
                                 "(an option of the swing problem; the contact problem is fitted by Levenberg-Marquardt on the "
                                 "stances that --train and --heldout pick)")  # fmt: skip
    if args.mass is not None and not args.mass > 0:
        raise ConfigurationError(f"--mass must be positive, got {args.mass}")
    momentum, files = None, None
    if args.ik or args.setup or args.trial == "opensim-subject01":
        ik, grf, osim, loads = files = _grf_files(args)
        side = args.side or "r"
        other = "l" if side == "r" else "r"
        found = foot_contact.opensim_stances(ik, grf, osim, in_degrees=args.in_degrees, external_loads=loads)
        if args.mass is not None:
            found = {k: [foot_contact.with_body_mass(s, args.mass) for s in v] for k, v in found.items()}
        train = _stance(found.get(side, []), args.train, "--train", f"{grf}: {side} foot")
        heldout = _stance(found.get(other, []), args.heldout, "--heldout", f"{grf}: {other} foot")
        momentum, recorded = (ik, osim), [s for v in found.values() for s in v]
    else:
        _csu_options(args)
        data = None if args.trial == "csu" else args.trial
        found = recorded = foot_contact.csu_stances(data, mass=_csu_mass(args))
        source = found[0].source if found else str(data or "the embedded CSU trial")
        if len(found) < 2 and not (args.train and args.heldout):
            raise ValueError(f"{source}: {len(found)} complete stance(s) found from the force plate above 20 N; the fit needs two")
        train = _stance(found, args.train, "--train", source, default=1)
        heldout = _stance(found, args.heldout, "--heldout", source, default=0)
        if train is heldout:
            raise ConfigurationError(f"--train and --heldout pick the same stance ({train.heel_strike:.3f}-{train.toe_off:.3f} s)")
    stances = _delayed_stances(args, files, train, heldout, recorded)
    free = None if not args.free else [f.strip() for f in args.free.split(",") if f.strip()]
    options = {"free": free, "friction": args.friction or foot_contact.FRICTION, "max_iter": args.max_iter, "out": out,
               "resume": bool(args.resume), "progress": not args.no_progress}  # fmt: skip
    if args.delay is None:
        delayed = foot_contact.fit_grf_delays(stances, **options)
    else:
        delayed = foot_contact.DelayedFit(foot_contact.fit_grf(*_at_delay(stances, args.delay, train, heldout), **options), args.delay, [])
    fit = delayed.fit
    result = fit.result
    result.write(out)
    entry, curves = (None, None) if momentum is None else _momentum(*momentum, fit, args.in_degrees)
    foot_contact.plot_grf(fit, out / "grf_fit.png", curves)
    from jaxmbd import dump_model

    write_atomic(out / "contact-fit.toml", dump_model(fit.model, name=f"foot with contacts fitted to {train.source} stance "
                                                      f"{train.heel_strike:.3f}-{train.toe_off:.3f} s"))  # fmt: skip
    _print_table(result)
    figures = {}
    for tag, stance in (("train", fit.train), ("heldout", fit.heldout)):
        r = fit.report[tag]
        figures.update({f"{tag}_grf_vertical_r": r["vertical"]["r"], f"{tag}_grf_vertical_rms_pct_bw": r["vertical"]["rms_bw_pct"],
                        f"{tag}_grf_ap_r": r["ap"]["r"], f"{tag}_grf_ap_rms_pct_bw": r["ap"]["rms_bw_pct"], f"{tag}_cop_rms_m": r["cop_rms_m"]})  # fmt: skip
        print(f"{'training' if tag == 'train' else 'held-out'} stance ({stance.side}) {stance.heel_strike:.3f}-{stance.toe_off:.3f} s: "
              f"vertical r {r['vertical']['r']:.3f}, RMS {r['vertical']['rms_bw_pct']:.1f} % BW; AP r {r['ap']['r']:.3f}, "
              f"RMS {r['ap']['rms_bw_pct']:.1f} % BW; CoP RMS {100 * r['cop_rms_m']:.1f} cm")  # fmt: skip
    first = foot_contact.contacts(fit.model)[0]
    return {
        "problem": "contact",
        "model_class": f"{first.law} normal force and {foot_contact.friction_text(first)} on {len(foot_contact.contacts(fit.model))} "
        f"contact spheres ({', '.join(c.name for c in foot_contact.contacts(fit.model))}; radius {first.radius:g} m) of a one-body "
        "foot whose motion is prescribed",
        "signals": "measured: vertical and anterior-posterior ground reaction (N) and centre of pressure (m) of each stance, the "
        "training stance's forces the target; prescribed: the foot's pose and velocity from the filtered markers (CSU) or IK "
        f"(OpenSim), in the frame of the treadmill belt, read {1000 * delayed.delay:+.0f} ms later than the force "
        f"({'fitted on the training stance' if args.delay is None else 'given by --delay'}); the held-out foot levelled to the "
        "training one from its kinematics alone",
        "kinematic_delay_s": delayed.delay,
        "delay_scan": delayed.scan,
        "train": _stance_entry(fit.train),
        "heldout": _stance_entry(fit.heldout),
        **figures,
        "warnings": foot_contact.plausibility(fit) + foot_contact.delay_warnings(delayed.delay, delayed.scan),
        **({} if entry is None else {"momentum": entry}),
        "fit": result.to_dict(),
    }


def _momentum(ik, osim, fit, in_degrees) -> tuple[dict, dict]:
    """(report section, curves) of the whole-body momentum prediction of the contact fit's stances
    (`problems.momentum_grf`), printed."""
    from .problems import momentum_grf

    prediction = momentum_grf.fit_momentum(momentum_grf.MomentumTrial.load(ik, osim, in_degrees=in_degrees), fit.train, fit.heldout_measured)
    entry = momentum_grf.report_entry(prediction)
    for tag in ("train", "heldout"):
        print(f"momentum balance, {'training' if tag == 'train' else 'held-out'} stance: vertical r {entry[f'{tag}_grf_vertical_r']:.3f}, "
              f"RMS {entry[f'{tag}_grf_vertical_rms_pct_bw']:.1f} % BW; AP r {entry[f'{tag}_grf_ap_r']:.3f}, "
              f"RMS {entry[f'{tag}_grf_ap_rms_pct_bw']:.1f} % BW; CoP RMS {100 * entry[f'{tag}_cop_rms_m']:.1f} cm (heel-strike delay "
              f"{1000 * entry['strike_delay_s']:.0f} ms)")  # fmt: skip
    return entry, prediction.curves


def _delayed_stances(args, files, train, heldout, recorded=None):
    """stances(delay): the stances `train` and `heldout` of the trial `args` name with the foot's
    motion read `delay` s later (the same heel strikes), or None when either window then leaves
    the kinematics (see `foot_contact.scan_delays`). `files`: the OpenSim trial's (ik, grf,
    osim, loads) from `_grf_files`, None for a CSU trial. Each delay's stances are read once
    (the scan's best one is asked for again); `recorded`: the trial's stances at delay 0 as the
    caller read them."""
    from .problems import foot_contact

    if files is not None:
        ik, grf, osim, loads = files

        def found_at(delay):
            found = foot_contact.opensim_stances(ik, grf, osim, in_degrees=args.in_degrees, external_loads=loads, delay=delay)
            return [s if args.mass is None else foot_contact.with_body_mass(s, args.mass) for v in found.values() for s in v]
    else:
        data, mass = (None if args.trial == "csu" else args.trial), _csu_mass(args)
        found_at = lambda delay: foot_contact.csu_stances(data, mass=mass, delay=delay)

    read = {} if recorded is None else {0.0: recorded}

    def stances(delay):
        if delay not in read:
            read[delay] = found_at(delay)
        found = read[delay]
        pick = lambda s: next((f for f in found if abs(f.heel_strike - s.heel_strike) < 1e-9 and f.side == s.side), None)
        a, b = pick(train), pick(heldout)
        return None if a is None or b is None else (a, b)

    return stances


def _at_delay(stances, delay, train, heldout):
    """stances(delay), or a ConfigurationError (--delay) when they leave the kinematics."""
    pair = stances(delay)
    if pair is None:
        raise ConfigurationError(f"--delay {delay:g}: the stances {train.heel_strike:.3f}-{train.toe_off:.3f} and "
                                 f"{heldout.heel_strike:.3f}-{heldout.toe_off:.3f} s read that much later leave the kinematics")  # fmt: skip
    return pair


def _stance(stances, window, option, source, default=0):
    """The stance of `stances` that `window` (heel strike, toe-off s, or None: stances[default]) names."""
    found = ", ".join(f"{s.heel_strike:.3f}-{s.toe_off:.3f}" for s in stances) or "none"
    if window is None:
        if len(stances) <= default:
            raise ValueError(f"{source}: {len(stances)} complete stance(s) found (vertical force above 20 N); the fit needs a "
                             "training and a held-out stance")  # fmt: skip
        return stances[default]
    for s in stances:
        if abs(s.heel_strike - window[0]) <= STANCE_TOLERANCE and abs(s.toe_off - window[1]) <= STANCE_TOLERANCE:
            return s
    raise ConfigurationError(f"{option} {window[0]:g} {window[1]:g}: no complete stance of {source} starts and ends within "
                             f"{STANCE_TOLERANCE:g} s of these times; found (heel strike-toe-off s): {found}")  # fmt: skip


def _stance_entry(stance):
    return {"source": stance.source, "side": stance.side, "t0_s": stance.heel_strike, "t1_s": stance.toe_off}


def _residual(args, out):
    from .problems import residual_loads

    ik, grf, osim = _opensim_files(args)
    if grf is None or osim is None:
        raise ConfigurationError("the residual problem needs --ik, --grf and --model (or --trial opensim-subject01)")
    free = None if not args.free else [f.strip() for f in args.free.split(",") if f.strip()]
    kwargs: dict[str, Any] = {} if free is None else {"free": free}
    if args.train or args.t0 is not None or args.t1 is not None:
        window = args.train or (args.t0, args.t1)
        if None in window:
            raise ConfigurationError("the residual problem's stride needs both ends: --train T0 T1, or --t0 and --t1")
        kwargs.update(t0=window[0], t1=window[1])
    result, report = residual_loads.fit_residuals(ik, grf, osim, out=out, resume=bool(args.resume), progress=not args.no_progress,
                                            max_iter=args.max_iter, **kwargs)
    result.write(out)
    _print_table(result)
    return {"problem": "residual", **report, "fit": result.to_dict()}


def _joint(args, out):
    from .problems import foot_contact, joint_gait, knee_swing_models

    refused = [k for k in ("free", "offset_torque", "swing_ablation", "t0", "t1") if getattr(args, k) not in (None, False)]
    if refused or args.optimizer != "lm":
        name = (refused or ["optimizer"])[0].replace("_", "-").replace("swing-ablation", "ablation")
        raise ConfigurationError(f"--{name} does not apply to the joint problem (it fits every swing and contact parameter by "
                                 "Levenberg-Marquardt; --train/--heldout pick the strides)")  # fmt: skip
    if args.swing_model == "auto":
        raise ConfigurationError("--swing-model auto chooses the class from the training swings of a trial; the joint problem fits "
                                 "one stride's swing: give passive or linear")  # fmt: skip
    if args.mass is not None and not args.mass > 0:
        raise ConfigurationError(f"--mass must be positive, got {args.mass}")
    momentum = args.stance == "momentum"
    if momentum and args.friction is not None:
        raise ConfigurationError("--friction is the contact stance's; --stance momentum has no contacts")
    if momentum and args.delay is not None:
        raise ConfigurationError("--delay is the contact stance's; --stance momentum has no contacts")
    files = None
    if args.ik or args.setup or args.trial == "opensim-subject01":
        ik, grf, osim, loads = files = _grf_files(args)
        by_side = joint_gait.opensim_strides(ik, grf, osim, in_degrees=args.in_degrees, mass=args.mass, external_loads=loads)
        side = args.side or "r"
        other = "l" if side == "r" else "r"
        train = _stride(by_side.get(side, []), args.train, f"{ik} {side}")
        heldout = _stride(by_side.get(other, []) + by_side.get(side, []) if args.heldout else by_side.get(other, []), args.heldout,
                          f"{ik} {other}", exclude=train)  # fmt: skip
        source = ik
    else:
        if momentum:
            raise ConfigurationError("--stance momentum needs the motion of every body: an OpenSim trial (--ik/--grf/--model, "
                                     "--setup or --trial opensim-subject01); the CSU trial has the right leg only")  # fmt: skip
        _csu_options(args)
        strides = joint_gait.csu_strides(None if args.trial == "csu" else args.trial, _csu_mass(args))
        source = "embedded CSU trial" if args.trial == "csu" else args.trial
        # the later stride trains (its markers are complete); the earlier one, whose stance has a marker gap, is held out
        train = _stride(strides[::-1], args.train, source)
        heldout = _stride(strides[::-1], args.heldout, source, exclude=train)
    model_class = knee_swing_models.MODEL_CLASSES[args.swing_model or SWING_MODEL["joint"]]
    if momentum:
        from .problems import joint_momentum

        fit = joint_momentum.fit_joint_momentum(train, heldout, ik, osim, model_class=model_class, in_degrees=args.in_degrees, max_iter=args.max_iter,
                                                out=out, resume=bool(args.resume), progress=not args.no_progress)  # fmt: skip
        about = joint_momentum.description(fit)
        notes = foot_contact.cop_warnings(train.stance, heldout.stance)
    else:
        friction = args.friction or foot_contact.FRICTION
        stances = _delayed_stances(args, files, train.stance, heldout.stance)
        if args.delay is None:  # the contact fit's scan on the training stance
            delay, scan = foot_contact.scan_delays(stances, friction=friction, out=out, resume=bool(args.resume), progress=not args.no_progress)
        else:
            delay, scan = args.delay, []
        if delay != 0.0:
            delayed = _at_delay(stances, delay, train.stance, heldout.stance)
            train, heldout = (dataclasses.replace(stride, stance=s) for stride, s in zip((train, heldout), delayed))
        fit = joint_gait.fit_joint(train, heldout, model_class=model_class, friction=friction, max_iter=args.max_iter,
                                   out=out, resume=bool(args.resume), progress=not args.no_progress)  # fmt: skip
        about = {**joint_gait.description(fit), "kinematic_delay_s": delay, "delay_scan": scan}
        notes = foot_contact.cop_warnings(train.stance, heldout.stance) + foot_contact.delay_warnings(delay, scan)
    fit.result.write(out)
    joint_gait.plot_joint(fit, out / "joint_fit.png")
    _print_table(fit.result)
    r = fit.report
    for tag, stride in (("train", train), ("heldout", heldout)):
        print(f"{'training' if tag == 'train' else 'held-out'} {stride.label}: swing knee RMSE {r[f'{tag}_knee_rmse_deg']:.2f} deg; stance "
              f"vertical GRF r {r[f'{tag}_grf_vertical_r']:.3f}, RMS {r[f'{tag}_grf_vertical_rms_pct_bw']:.1f} % BW; AP r "
              f"{r[f'{tag}_grf_ap_r']:.3f}, RMS {r[f'{tag}_grf_ap_rms_pct_bw']:.1f} % BW; CoP RMS {100 * r[f'{tag}_cop_rms_m']:.1f} cm")  # fmt: skip
    return {"problem": "joint", **about, "source": source, "train": train.window(), "heldout": heldout.window(),
            **r, "warnings": notes, "fit": fit.result.to_dict()}  # fmt: skip


def _stride(strides, window, source, exclude=None):
    """The first of `strides` inside `window` (t0, t1) s (any when None), other than `exclude`."""
    found = [s for s in strides if s is not exclude and (window is None or (window[0] - 1e-6 <= min(s.stance.heel_strike, s.swing.time[0])
             and max(s.stance.toe_off, s.swing.time[-1]) <= window[1] + 1e-6))]  # fmt: skip
    if not found:
        what = "" if window is None else f" inside {window[0]}-{window[1]} s"
        have = [s.label for s in strides if s is not exclude]
        raise ValueError(f"{source}: no complete stride (stance and swing of one foot){what} for the joint fit; found {have or 'none'}")
    return found[0]


def _print_table(result):
    print(result.table())
    print(f"status: {result.status} ({result.message}); {len(result.history)} iterations, loss {result.loss:.6g}")
    for w in result.identifiability:
        print(f"identifiability: {w}")
