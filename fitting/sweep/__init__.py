"""Batched design sweeps and design optimisation (`jaxmbd.fitting.sweep`).

Many variants of one model, one jitted vmapped analysis, one CSV row each. A `Design` names the
free model leaves (`Variable`: a `ParameterSet` path with a range) and draws design points from
a sampler (grid, random, Latin hypercube, or an explicit table). `sweep` runs one `Analysis`
("kinematics" for driven models, "simulate" for forward dynamics, "inverse_dynamics" along a
measured `Motion`: the model's drivers replaced by an angle driver through data) on every
design: jit once, `vmap` over chunks of designs, each chunk sharded over all local devices
along a 1-D mesh, and appends each chunk's rows to a CSV at once (flushed and fsynced), so an
interrupted sweep loses only the chunk in flight and `resume=True` continues after the rows
already written. The output folder holds one sweep only (configuration fingerprint in
sweep_meta.json, atomic rewrites, a writer lock). Design values outside the physical range of
the leaf they set (`check_physical`) are refused before anything runs. Each design carries its
own status (`STATUS`: the `jaxmbd.RESULTS` codes 0-5, plus the sweep's own checks 10
"near-singular posture" (singularity margin below `Analysis.min_margin`) and 11 "branch jump"
(a body coordinate moving more than `Analysis.max_jump` between two samples)) and failure time;
a failing design never stops the others. With several `jax.distributed` processes, process p
runs the designs with index % nprocess == p and writes sweep-<p>.csv (`merge_tables` joins them).

Metrics per design (`Metrics`; names carry the quantity; units in `units.json` beside the CSV):
`<driver>_reaction_peak`, `<driver>_reaction_rms` (N or N m: the driver's force or torque),
`<driver>_work` (J: integral of the power P = reaction * f'(t), f the driver's prescribed
coordinate, trapezoid rule; P > 0 when the driver feeds energy in), `<driver>_power_peak` (W, max |P|),
`<joint>_force_peak`, `<joint>_force_rms` (N: |(Fx, Fy)| of each joint's reaction on its first
body), `<coordinate>_range` (m or rad: max - min of a chosen body coordinate), `max_violation`
(m or rad: max |Phi|), `singularity_margin` (min over the saved times of the smallest singular
value of the constraint Jacobian Phi_q, by `jaxmbd.smallest_singular_values`: inverse iteration
warm-started along the motion, for a kinematic analysis its own `Solution.jacobian_sigma_min`,
the minimum recomputed by the exact Jacobi SVD) and
`<name>_tracking_rms` (`Tracking`; m or rad: RMS of a coordinate minus data interpolated
linearly at the saved times, over the samples inside the data's time span). Metrics use only
the samples before `t_fail_s`; a design failing at t0 has nan ones.

Modules, one job each: `design` (variables, samplers, physical ranges), `analysis` (what runs
on one design), `metrics` (the columns and the sweep checks), `run` (the batched, sharded run),
`table` (sweep.csv), `store` (sweep_meta.json), `lock` (one writer per folder), `plots`,
`optimize` (gradient-based design optimisation from the best designs), `config` (the TOML
reader) and `cli` (`jaxmbd sweep`).
"""

from .analysis import Analysis as Analysis
from .analysis import Motion as Motion
from .analysis import analysis_model as analysis_model
from .analysis import solve_design as solve_design
from .design import Design as Design
from .design import Variable as Variable
from .design import check_physical as check_physical
from .design import lower_bound as lower_bound
from .metrics import STATUS as STATUS
from .metrics import SWEEP_RESULTS as SWEEP_RESULTS
from .metrics import Metrics as Metrics
from .metrics import Tracking as Tracking
from .metrics import metric_units as metric_units
from .optimize import MetricBound as MetricBound
from .optimize import optimize_designs as optimize_designs
from .plots import pareto_front as pareto_front
from .plots import plot_sweep as plot_sweep
from .run import evaluator as evaluator
from .run import merge_tables as merge_tables
from .run import sweep as sweep
from .table import read_table as read_table
