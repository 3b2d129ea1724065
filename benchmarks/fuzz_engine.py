"""Fuzz the engine's analyses and the command line with bad arguments, bad model values, stiff
numerics and interrupted or corrupted fits and sweeps (the companion of `fuzz_inputs.py`, which
fuzzes the data files).

Each case states what it expects: an error naming a word (the argument, field or file at fault),
a failure status with its time, or a warning status. Outcomes:

* clear: the expected error or status came, and its message names the expected word;
* unclear: an error of another type, a traceback, or a message without the expected word;
* silent: status 0 or exit 0 where a failure or warning was expected, or a non-finite result.

Usage: `python benchmarks/fuzz_engine.py [--json FILE]`; prints JSON counts and the unclear and
silent cases; exit 1 when there are any.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import tempfile
import warnings
from collections.abc import Callable

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from fuzz_inputs import run_cli  # noqa: E402 - the sibling harness's in-process command line

NAN, INF = float("nan"), float("inf")


@dataclasses.dataclass
class Case:
    """`run()` returns a Solution (API) or (exit code, stderr) (CLI); `names` must appear in the
    error message; `status` is the expected failure or warning code of a returned Solution."""

    name: str
    run: Callable
    names: str = ""
    status: int | None = None


def api_cases() -> list[Case]:
    """Bad arguments and model values through `simulate` and `kinematics`, stiff numerics."""
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import jaxmbd
    from jaxmbd import RESULTS

    pendulum = jaxmbd.load_model(jaxmbd.io.zoo_path("double-pendulum"))
    four_bar = jaxmbd.load_model(jaxmbd.io.zoo_path("four-bar"))
    cases = []
    bad_args = [
        ("dt", dict(dt=0.0)), ("dt", dict(dt=-1e-3)), ("dt", dict(dt=NAN)), ("dt", dict(dt=INF)),
        ("whole number", dict(dt=3e-3)), ("t1", dict(t1=INF)), ("t1", dict(t1=NAN)), ("t1", dict(t1=-1.0)),
        ("t1", dict(t1=0.0)), ("t0", dict(t0=NAN)), ("save_every", dict(save_every=0)),
        ("save_every", dict(save_every=-1)), ("save_every", dict(save_every=3)), ("save_every", dict(save_every=2.5)),
        ("saved samples", dict(t1=1e5, dt=1e-6)), ("solver", dict(solver="rk4")), ("checks", dict(checks=1e-3)),
    ]  # fmt: skip
    for word, kwargs in bad_args:
        options = dict(t1=0.1, dt=1e-3) | kwargs
        cases.append(Case(f"simulate {kwargs}", lambda o=options: jaxmbd.simulate(pendulum, **o), word))
    # option objects refuse bad values when made, before any run
    bad_options = [
        ("rtol", "Adaptive(Tsit5, rtol=0)", lambda: jaxmbd.Adaptive(diffrax.Tsit5(), rtol=0.0)),
        ("rtol", "Adaptive(Tsit5, rtol=nan)", lambda: jaxmbd.Adaptive(diffrax.Tsit5(), rtol=NAN)),
        ("atol", "Adaptive(Dopri5, atol=-1)", lambda: jaxmbd.Adaptive(diffrax.Dopri5(), atol=-1.0)),
        ("max_steps", "Adaptive(Tsit5, max_steps=0)", lambda: jaxmbd.Adaptive(diffrax.Tsit5(), max_steps=0)),
        ("max_violation", "Checks(max_violation=0)", lambda: jaxmbd.Checks(max_violation=0.0)),
        ("max_violation", "Checks(max_violation=nan)", lambda: jaxmbd.Checks(max_violation=NAN)),
        ("energy_tolerance", "Checks(energy_tolerance=0)", lambda: jaxmbd.Checks(energy_tolerance=0.0)),
        ("energy_tolerance", "Checks(energy_tolerance=nan)", lambda: jaxmbd.Checks(energy_tolerance=NAN)),
        ("integrator", "solver_named('euler')", lambda: jaxmbd.solver_named("euler")),
        ("integrator", "solver_named('')", lambda: jaxmbd.solver_named("")),
        ("unroll", "RK4(unroll=0)", lambda: jaxmbd.RK4(unroll=0)),
        ("ramp", "ContactMemory(ramp=-1)", lambda: jaxmbd.ContactMemory(ramp=-1.0)),
    ]  # fmt: skip
    for word, label, make in bad_options:
        cases.append(Case(f"simulate with {label}", lambda m=make: jaxmbd.simulate(pendulum, 0.1, 1e-3, solver=m()), word))
    for word, kwargs in [("dt", dict(dt=0.0)), ("t1", dict(t1=INF)), ("dt", dict(dt=NAN)), ("whole number", dict(dt=0.03)),
                         ("tol", dict(tol=0.0)), ("max_iter", dict(max_iter=0)), ("t1", dict(t1=-1.0))]:  # fmt: skip
        options = dict(t1=0.1, dt=0.01) | kwargs
        cases.append(Case(f"kinematics {kwargs}", lambda o=options: jaxmbd.kinematics(four_bar, **o), word))
    bad_values = [
        ("mass", lambda m: m.replace(mass=m.mass.at[0].set(0.0))), ("mass", lambda m: m.replace(mass=-m.mass)),
        (".mass", lambda m: m.replace(mass=m.mass.at[1].set(NAN))), (".mass", lambda m: m.replace(mass=m.mass.at[0].set(INF))),
        ("inertia", lambda m: m.replace(inertia=m.inertia.at[0].set(0.0))),
        (".inertia", lambda m: m.replace(inertia=m.inertia.at[0].set(NAN))),
        (".gravity", lambda m: m.replace(gravity=jnp.asarray([0.0, NAN]))),
        (".gravity", lambda m: m.replace(gravity=jnp.asarray([INF, -9.81]))),
        ("alpha", lambda m: m.replace(alpha=jnp.asarray(-5.0))), (".alpha", lambda m: m.replace(alpha=jnp.asarray(NAN))),
        ("beta", lambda m: m.replace(beta=jnp.asarray(-1.0))), (".q0", lambda m: m.replace(q0=m.q0.at[0, 0].set(NAN))),
        (".qd0", lambda m: m.replace(qd0=m.qd0.at[0, 2].set(INF))),
    ]  # fmt: skip
    for word, change in bad_values:
        cases.append(Case(f"simulate with {word} changed", lambda c=change: jaxmbd.simulate(c(pendulum), 0.1, 1e-3), word))
        cases.append(Case(f"kinematics with {word} changed", lambda c=change: jaxmbd.kinematics(c(four_bar), 0.1, 0.01), word))
    huge = four_bar.replace(mass=four_bar.mass.at[1].set(1e308))
    cases.append(Case("kinematics, a body of 1e308 kg", lambda: jaxmbd.kinematics(huge, 0.1, 0.01, throw=False), status=RESULTS.nonfinite))
    cases.append(Case("simulate, a body of 1e308 kg", lambda: jaxmbd.simulate(pendulum.replace(mass=pendulum.mass.at[0].set(1e308)), 0.1, 1e-3, throw=False),
                      status=RESULTS.nonfinite))  # fmt: skip
    traced = jax.jit(lambda g: jaxmbd.kinematics(four_bar.replace(gravity=g), 0.1, 0.01, throw=False))
    cases.append(Case("kinematics, NaN gravity traced", lambda: traced(jnp.asarray([0.0, NAN])), status=RESULTS.nonfinite))
    spring = jaxmbd.load_model(jaxmbd.io.zoo_path("spring-pendulum"))
    for k, integrator, dt, code in [(1e6, "rk4", 5e-5, RESULTS.energy_drift), (1e6, "gill", 5e-5, RESULTS.energy_drift),
                                    (1e6, "rk4", 1e-3, RESULTS.constraint_violation), (1e4, "rk4", 2e-3, RESULTS.energy_drift),
                                    (1e8, "rk4", 1e-3, None), (1e6, "tsit5", 1e-3, None)]:  # fmt: skip
        stiff = eqx.tree_at(lambda m: m.forces[0].k, spring, jnp.asarray(k))
        q, qd, _ = jaxmbd.assemble(stiff)
        stiff = stiff.replace(q0=q, qd0=qd)
        every = 1 if integrator == "tsit5" else round(1e-2 / dt) if dt < 1e-2 else 1
        run = lambda m=stiff, i=integrator, h=dt: jaxmbd.simulate(m, 0.5, h, solver=jaxmbd.SOLVERS[i], save_every=every, throw=False)
        cases.append(Case(f"spring pendulum k={k:g} {integrator} dt={dt:g}", run, status=code))
    few = eqx.tree_at(lambda m: m.forces[0].k, spring, jnp.asarray(1e4))
    for integrator in ("tsit5", "dopri5", "kvaerno5"):
        solver = dataclasses.replace(jaxmbd.SOLVERS[integrator], max_steps=40)
        cases.append(Case(f"{integrator} out of steps", lambda s=solver: jaxmbd.simulate(few, 0.5, 1e-3, solver=s, throw=False),
                          status=RESULTS.max_steps_reached))  # fmt: skip
    return cases


def cli_cases(work: pathlib.Path) -> list[Case]:
    """Bad command lines of simulate, kinematics, sweep and fit (in-process `jaxmbd.cli.main`)."""
    out = str(work / "o.csv")
    lines = [
        ("dt", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "0", "--out", out]),
        ("dt", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "nan", "--out", out]),
        ("t1", ["simulate", "double-pendulum", "--t1", "inf", "--dt", "0.001", "--out", out]),
        ("t1", ["kinematics", "four-bar", "--t1", "-1", "--dt", "0.01", "--out", out]),
        ("whole number", ["kinematics", "four-bar", "--t1", "0.1", "--dt", "0.03", "--out", out]),
        ("alpha", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "0.001", "--alpha", "-5", "--out", out]),
        ("alpha", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "0.001", "--alpha", "nan", "--out", out]),
        ("beta", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "0.001", "--beta", "-1", "--out", out]),
        ("energy_tolerance", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "0.001", "--energy-tolerance", "0", "--out", out]),
        ("--integrator", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "0.001", "--integrator", "euler", "--out", out]),
        ("--dt", ["simulate", "double-pendulum", "--t1", "0.1", "--dt", "fast", "--out", out]),
        ("--t1", ["simulate", "double-pendulum", "--dt", "0.001", "--out", out]),
        ("saved samples", ["simulate", "double-pendulum", "--t1", "1e5", "--dt", "1e-6", "--out", out]),
        ("no-such-model", ["simulate", "no-such-model", "--t1", "0.1", "--dt", "0.001", "--out", out]),
        ("degrees of freedom", ["kinematics", "double-pendulum", "--t1", "0.1", "--dt", "0.01", "--out", out]),
        ("missing.toml", ["sweep", str(work / "missing.toml"), "--out", str(work / "sweep")]),
        ("no-fit", ["fit", "--resume", str(work / "no-fit")]),
    ]  # fmt: skip
    broken = work / "broken.toml"
    broken.write_text('[model]\nzoo = "four-bar"\n[[design\nname = "x"\n')
    lines.append(("broken.toml", ["sweep", str(broken), "--out", str(work / "sweep2")]))
    return [Case(" ".join(line), lambda a=line: run_cli(a, False), word) for word, line in lines]


def classify(case: Case) -> tuple[str, str]:
    """(outcome, detail) of one case."""
    from jaxmbd import ModelError, SimulationError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = case.run()
        except (ValueError, ModelError, SimulationError, OSError) as e:
            text = str(e)
            ok = case.names.lower() in text.lower() and case.status is None
            return ("clear" if ok else "unclear"), f"{type(e).__name__}: {text[:240]}"
        except Exception as e:  # noqa: BLE001 - any other exception is a finding
            return "unclear", f"{type(e).__name__}: {str(e)[:240]}"
    if isinstance(result, tuple):  # command line
        code, stderr = result
        lines = [ln for ln in stderr.splitlines() if ": error:" in ln]
        if "Traceback" in stderr or code not in (0, 2):
            return "unclear", f"exit {code}: {stderr.strip()[-240:]}"
        if code == 0:
            return "silent", "exit 0"
        ok = len(lines) == 1 and case.names.lower() in lines[0].lower()
        return ("clear" if ok else "unclear"), (lines or [stderr.strip()[-240:]])[0][:240]
    status = int(np.asarray(result.status))
    finite = all(np.all(np.isfinite(np.asarray(x))) for x in (result.q, result.qd, result.lam, result.reactions))
    if status == 0 and not finite:
        return "silent", "status 0 with non-finite results"
    if case.status is None:
        return ("clear" if finite else "silent"), f"status {status}"
    t_fail = float(result.t_fail)
    held = finite or t_fail == float(np.asarray(result.t)[0])  # nothing good to hold when it failed at t0
    if status == case.status and np.isfinite(t_fail) and held:
        return "clear", f"status {status} at t = {float(result.t_fail):.4g} s"
    if status == 0:
        return "silent", f"status 0, expected {case.status}"
    return "unclear", f"status {status}, expected {case.status}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="also write the full outcome list here")
    args = parser.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    with tempfile.TemporaryDirectory(prefix="jaxmbd-fuzz-engine-") as tmp:
        cases = api_cases() + cli_cases(pathlib.Path(tmp))
        outcomes = []
        for case in cases:
            outcome, detail = classify(case)
            outcomes.append(dict(case=case.name, outcome=outcome, detail=detail))
    counts = {k: sum(o["outcome"] == k for o in outcomes) for k in ("clear", "unclear", "silent")}
    counts["total"] = len(outcomes)
    bad = [o for o in outcomes if o["outcome"] != "clear"]
    print(json.dumps({"counts": counts, "unclear_and_silent": bad}, indent=1))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(outcomes, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
