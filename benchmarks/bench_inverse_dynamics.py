"""`jaxmbd inverse-dynamics` against OpenSim 4.6's InverseDynamicsTool on the same files, as a
user runs both: each in a new process, model loading and file writing included, no plots.

Trials (written to a scratch folder, each with its own InverseDynamicsTool setup that both tools
run: 6 Hz coordinate filter, muscles excluded):

* `walk`: OpenSim's subject01 walk as recorded (2.5 s, 151 coordinate samples).
* `cyclesN`: N repetitions of its recorded right stride (heel strike 0.6167 s to the next,
  1.85 s), made periodic by removing the linear drift of every coordinate and load column
  between the two heel strikes, each repetition shifted by the stride period (1.233 s).
* `strides`: `--strides` single-stride trials, that periodic stride time-scaled by 0.9 to 1.1
  (slower to faster walking: 67 to 82 coordinate samples) and resampled at 60 and 600 Hz.
  They share one model file. OpenSim runs them in a loop in one process; jaxmbd in one process through
  `jaxmbd.biomech.opensim_inverse_dynamics_batch` (one vmapped engine call).

jaxmbd runs cold (an empty per-user cache folder: tracing and XLA compilation included) and warm
(the same folder again: the command line keeps traced and compiled programs there). For each
run the report's engine times give compilation apart from the solve. Agreement: Pearson r and
RMS difference (fraction of OpenSim's peak) of every column against OpenSim's output.

    python benchmarks/bench_inverse_dynamics.py [--quick] [--repeats R] [--strides N] [--data DIR]
        [--baseline-python PYTHON]

`--baseline-python` names the interpreter of another environment with another jaxmbd installed
(e.g. `python -m venv old && old/bin/pip install -e OLD_TREE`). Its runs (`baseline_cold`,
`baseline_warm`) are interleaved with this environment's on every trial, and the report names
the files its `jaxmbd`, `jaxmbd.datasets` and `jaxmbd.fitting` were imported from (refused when
they are this environment's). Every jaxmbd run starts in the scratch folder, so that no source
tree in the working folder shadows the installed package.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np


ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "datasets" / "opensim-subject01"
#: The recorded right stride: coordinate samples [37, 111) at 60 Hz (0.6167 s to 1.85 s).
STRIDE_FRAMES = (37, 111)
IK_RATE, GRF_RATE = 60, 600

OPENSIM_RUNNER = """
import json, os, sys, time
start = time.perf_counter()
import opensim
opensim.Logger.setLevelString("error")
imported = time.perf_counter()
for setup in sys.argv[1:]:
    os.chdir(os.path.dirname(setup))
    assert opensim.InverseDynamicsTool(setup).run(), setup
print(json.dumps({"import_s": imported - start, "run_s": time.perf_counter() - imported}))
"""

JAXMBD_BATCH_RUNNER = """
import json, sys, time, warnings
start = time.perf_counter()
import jax
jax.config.update("jax_enable_x64", True)
from jaxmbd.biomech import opensim_inverse_dynamics_batch
from jaxmbd.biomech.cli import use_compilation_cache
imported = time.perf_counter()
out, setups = sys.argv[1], sys.argv[2:]
use_compilation_cache()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    results = opensim_inverse_dynamics_batch(setups)
solved = time.perf_counter()
for k, result in enumerate(results):
    result.write(f"{out}/{k:03d}")
print(json.dumps({"import_s": imported - start, "batch_s": solved - imported, "write_s": time.perf_counter() - solved,
                  "engine": results[0].report["engine"]}))
"""


def _storage(path):
    from jaxmbd.datasets import read_storage

    return read_storage(path)


def _periodic_stride(ik, grf):
    """(ik (74, ncol), grf (740, ncol)) of the recorded right stride with each column's drift
    between its heel strike and the next removed, so that repeating it is continuous."""
    a, b = STRIDE_FRAMES
    ga, gb = a * GRF_RATE // IK_RATE, b * GRF_RATE // IK_RATE

    def detrend(data, i, j):
        ramp = np.arange(j - i)[:, None] / (j - i)
        return data[i:j] - ramp * (data[j] - data[i])

    return detrend(np.asarray(ik.data), a, b), detrend(np.asarray(grf.data), ga, gb)


def _write_trial(folder: pathlib.Path, ik, grf, ik_data, grf_data, ik_time, grf_time, model=None) -> pathlib.Path:
    """Coordinates, loads and an InverseDynamicsTool setup over the whole file in `folder`, with
    a copy of the model there unless `model` names the one file that all strides share."""
    from jaxmbd.datasets import write_storage

    folder.mkdir(parents=True, exist_ok=True)
    if model is None:
        model = folder / "subject01.osim"
        shutil.copy(DATA / "subject01.osim", model)
    write_storage(folder / "ik.mot", ik_time, ik.columns, ik_data, title="coordinates", in_degrees=True)
    write_storage(folder / "grf.mot", grf_time, grf.columns, grf_data, title="ground reactions")
    xml = (DATA / "subject01_walk_grf.xml").read_text().replace("subject01_walk_grf.mot", "grf.mot")
    (folder / "loads.xml").write_text(xml)
    setup = folder / "setup.xml"
    setup.write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000"><InverseDynamicsTool name="bench">'
        f"<model_file>{model}</model_file><results_directory>.</results_directory>"
        f"<time_range>{ik_time[0]:.10g} {ik_time[-1]:.10g}</time_range><forces_to_exclude>Muscles</forces_to_exclude>"
        "<external_loads_file>loads.xml</external_loads_file><coordinates_file>ik.mot</coordinates_file>"
        "<lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>"
        "<output_gen_force_file>opensim_id.sto</output_gen_force_file></InverseDynamicsTool></OpenSimDocument>\n"
    )
    return setup


def build_trials(scratch: pathlib.Path, cycles: list[int], strides: int) -> dict:
    """{name: [setup paths]} of the trials in the module docstring."""
    from scipy.interpolate import CubicSpline

    ik, grf = _storage(DATA / "subject01_walk_IK.mot"), _storage(DATA / "subject01_walk_grf.mot")
    trials = {"walk": [_write_trial(scratch / "walk", ik, grf, ik.data, grf.data, ik.time, grf.time)]}
    ik_cycle, grf_cycle = _periodic_stride(ik, grf)
    for count in cycles:
        n, g = count * len(ik_cycle), count * len(grf_cycle)
        trials[f"cycles{count}"] = [_write_trial(scratch / f"cycles{count}", ik, grf, np.tile(ik_cycle, (count, 1)),
                                                 np.tile(grf_cycle, (count, 1)), np.arange(n) / IK_RATE, np.arange(g) / GRF_RATE)]  # fmt: skip
    period = len(ik_cycle) / IK_RATE
    closed = lambda data: np.vstack([data, data[:1]])
    ik_spline = CubicSpline(np.linspace(0, period, len(ik_cycle) + 1), closed(ik_cycle), bc_type="periodic")
    grf_spline = CubicSpline(np.linspace(0, period, len(grf_cycle) + 1), closed(grf_cycle), bc_type="periodic")
    setups, model = [], scratch / "strides" / "subject01.osim"
    model.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(DATA / "subject01.osim", model)
    for k in range(strides):
        frames = int(round(len(ik_cycle) * (0.9 + 0.2 * k / max(strides - 1, 1))))
        scale = frames / len(ik_cycle)  # whole coordinate frames, so that both files end together
        ti, tg = np.arange(frames + 1) / IK_RATE, np.arange(frames * GRF_RATE // IK_RATE + 1) / GRF_RATE
        setups.append(_write_trial(scratch / "strides" / f"{k:03d}", ik, grf, ik_spline(ti / scale), grf_spline(tg / scale), ti, tg, model))
    trials["strides"] = setups
    return trials


def _wall(command, env=None, cwd=None) -> tuple[float, str]:
    """(wall seconds, stdout) of a command in a new process; raises with its stderr on failure."""
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=cwd)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, command))} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return wall, done.stdout


def _jaxmbd_env(cache: pathlib.Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "PYTHONPATH")}
    env["XDG_CACHE_HOME"] = str(cache)
    return env


WHERE = ("import json, jaxmbd, jaxmbd.datasets, jaxmbd.fitting; "
         "print(json.dumps({m.__name__: m.__file__ for m in (jaxmbd, jaxmbd.datasets, jaxmbd.fitting)}))")  # fmt: skip


def imported_from(python: str, scratch: pathlib.Path) -> dict:
    """{module: file} of the jaxmbd packages that `python` imports when started in `scratch`."""
    return json.loads(_wall([python, "-c", WHERE], env=_jaxmbd_env(scratch / "cache" / "where"), cwd=scratch)[1].strip().splitlines()[-1])


def _cold_warm(command, scratch, cache, read) -> list[dict]:
    """A jaxmbd command run from `scratch` with an empty cache folder (cold), then again (warm):
    {"wall_s": ..., **read(stdout)} of each run."""
    shutil.rmtree(cache, ignore_errors=True)
    runs = []
    for _ in range(2):
        wall, out = _wall(command, env=_jaxmbd_env(cache), cwd=scratch)
        runs.append({"wall_s": wall, **read(out)})
    return runs


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _agreement(ours_paths, theirs_paths) -> dict:
    """Worst Pearson r and RMS difference / OpenSim's peak over all columns of all trials."""
    worst_r, worst_rms = 1.0, 0.0
    for ours_path, theirs_path in zip(ours_paths, theirs_paths):
        ours, theirs = _storage(ours_path), _storage(theirs_path)
        if len(ours.time) != len(theirs.time) or not np.allclose(ours.time, theirs.time, atol=1e-6):
            raise RuntimeError(f"{ours_path} and {theirs_path} have different times")
        for column in theirs.columns:
            a, b = np.asarray(ours.column(column)), np.asarray(theirs.column(column))
            peak = float(np.max(np.abs(b)))
            if peak < 1e-6:
                continue
            worst_rms = max(worst_rms, float(np.sqrt(np.mean((a - b) ** 2))) / peak)
            worst_r = min(worst_r, float(np.corrcoef(a, b)[0, 1]))
    return {"worst_r": worst_r, "worst_rms_over_peak": worst_rms}


def _single(name, setup, scratch, repeats, pythons) -> dict:
    """OpenSim, then jaxmbd cold and warm in each environment of `pythons` {label: interpreter},
    each in new processes."""
    row: dict = {"samples": len(_storage(setup.parent / "ik.mot").time), "opensim": []}
    for r in range(repeats):
        wall, out = _wall([sys.executable, "-c", OPENSIM_RUNNER, str(setup)])
        row["opensim"].append({"wall_s": wall, **_last_json(out)})
        for label, python in pythons.items():
            out_dir = setup.parent / label
            command = [python, "-m", "jaxmbd", "inverse-dynamics", "--setup", str(setup), "--out", str(out_dir)]

            def engine(_, out_dir=out_dir):
                report = json.loads((out_dir / "report.json").read_text())["engine"]
                return {"engine_compile_s": report["compile_s"], "engine_solve_s": report["solve_s"], "padded_samples": report["padded_samples"]}

            for kind, run in zip(("cold", "warm"), _cold_warm(command, scratch, scratch / "cache" / f"{name}-{label}-{r}", engine)):
                row.setdefault(f"{label}_{kind}", []).append(run)
    row["agreement"] = _agreement([setup.parent / "jaxmbd" / "inverse_dynamics.sto"], [setup.parent / "opensim_id.sto"])
    best = lambda runs: min(x["wall_s"] for x in runs)
    row["warm_over_opensim"] = best(row["jaxmbd_warm"]) / best(row["opensim"])
    row["cold_over_opensim"] = best(row["jaxmbd_cold"]) / best(row["opensim"])
    return row


def _batch(setups, scratch, repeats, pythons) -> dict:
    """OpenSim's loop over the strides against jaxmbd's one batch (cold, then warm) in each
    environment of `pythons`."""
    row: dict = {"strides": len(setups), "samples": [len(_storage(s.parent / "ik.mot").time) for s in (setups[0], setups[-1])],
                 "opensim_loop": []}  # fmt: skip
    for r in range(repeats):
        wall, out = _wall([sys.executable, "-c", OPENSIM_RUNNER, *map(str, setups)])
        row["opensim_loop"].append({"wall_s": wall, **_last_json(out)})
        for label, python in pythons.items():
            command = [python, "-c", JAXMBD_BATCH_RUNNER, str(scratch / f"strides-{label}"), *map(str, setups)]
            for kind, run in zip(("cold", "warm"), _cold_warm(command, scratch, scratch / "cache" / f"strides-{label}-{r}", _last_json)):
                row.setdefault(f"{label}_batch_{kind}", []).append(run)
    best = lambda runs: min(x["wall_s"] for x in runs)
    row["opensim_over_warm"] = best(row["opensim_loop"]) / best(row["jaxmbd_batch_warm"])
    row["opensim_over_cold"] = best(row["opensim_loop"]) / best(row["jaxmbd_batch_cold"])
    ours = [scratch / "strides-jaxmbd" / f"{k:03d}" / "inverse_dynamics.sto" for k in range(len(setups))]
    row["agreement"] = _agreement(ours, [s.parent / "opensim_id.sto" for s in setups])
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one repeat, 4 cycles only, 20 strides")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--strides", type=int, default=100)
    parser.add_argument("--data", type=pathlib.Path, help="the opensim-subject01 folder (default ../shared/datasets/opensim-subject01)")
    parser.add_argument("--baseline-python", help="the interpreter of another environment with another jaxmbd installed, timed beside this one")
    parser.add_argument("--keep", type=pathlib.Path, help="write the trials here and keep them (default: a temporary folder)")
    args = parser.parse_args()
    global DATA
    DATA = args.data or DATA
    repeats, cycles, strides = (1, [4], 20) if args.quick else (args.repeats, [4, 8], args.strides)
    scratch = (args.keep or pathlib.Path(tempfile.mkdtemp(prefix="bench_id_"))).resolve()
    trials = build_trials(scratch, cycles, strides)
    import jax

    pythons = {"jaxmbd": sys.executable}
    report: dict = {"machine": {"cpus": os.cpu_count(), "load_average_before": os.getloadavg()[0], "jax": jax.__version__,
                                "python": sys.version.split()[0]}, "imported_from": {"jaxmbd": imported_from(sys.executable, scratch)}}  # fmt: skip
    if args.baseline_python:
        args.baseline_python = os.path.abspath(shutil.which(args.baseline_python) or args.baseline_python)  # the runs start in scratch
        report["imported_from"]["baseline"] = imported_from(args.baseline_python, scratch)
        if report["imported_from"]["baseline"] == report["imported_from"]["jaxmbd"]:
            raise SystemExit(f"--baseline-python {args.baseline_python} imports the same jaxmbd files as this environment")
        pythons["baseline"] = args.baseline_python
    report["trials"] = {name: _single(name, setups[0], scratch, repeats, pythons) for name, setups in trials.items() if name != "strides"}
    report["strides"] = _batch(trials["strides"], scratch, repeats, pythons)
    report["machine"]["load_average_after"] = os.getloadavg()[0]
    if args.keep is None:
        shutil.rmtree(scratch, ignore_errors=True)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
