"""Signal processing for gait data (host-side NumPy/SciPy): filtering, resampling, gait events,
stride cutting and normalisation, centre-of-pressure masking. Time axis is axis 0 throughout.

Filters (the project's only ones): `lowpass` is SciPy's zero-phase Butterworth (`sosfiltfilt`),
for data that no reference tool dictates. Two reproduce a reference's arithmetic to round-off, so
that results match it (and its regression files) to 1e-12, which SciPy's filters do not (other
discretisation and start-up): `butterworth3_zero_lag`, OpenSim's `Signal::LowpassIIR` (for
`opensim_coordinate_filter`), and `winter_filtfilt`, the dual-pass second-order filter of Winter
as in the Cleveland State `leg2d.m` (trapezoidal steps on uneven times, derivatives included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from scipy.interpolate import BSpline

    from ._records import PlanarGaitTrial


def _interp_nan(x: np.ndarray) -> np.ndarray:
    """Linear interpolation over interior NaN runs along axis 0 (x is (n, k))."""
    out = x.copy()
    idx = np.arange(x.shape[0])
    for k in range(x.shape[1]):
        bad = np.isnan(x[:, k])
        if not bad.any():
            continue
        if bad.all() or bad[0] or bad[-1]:
            raise ValueError(f"column {k}: NaN at the start or end of the signal cannot be interpolated")
        out[bad, k] = np.interp(idx[bad], idx[~bad], x[~bad, k])
    return out


def lowpass(values: npt.ArrayLike, rate: float, cutoff: float = 6.0, order: int = 4, *, nan: str = "raise") -> np.ndarray:
    """Zero-lag low-pass Butterworth along axis 0 (design ``order``, run forward and back).

    ``values`` (n, ...) sampled at ``rate`` Hz; ``cutoff`` Hz (OpenSim filters coordinates at
    6 Hz) must lie below Nyquist. The two passes double the effective order and put the
    cut-off at -6 dB. ``nan``: "raise" (ValueError naming the column), "interpolate"
    (interior gaps filled linearly, output has no NaN) or "keep" (interpolate, filter, then
    put the NaN back). Uses ``scipy.signal.butter(..., output="sos")`` and ``sosfiltfilt``.
    """
    from scipy.signal import butter, sosfiltfilt

    x = np.asarray(values, dtype=np.float64)
    if x.ndim == 0 or x.shape[0] < 2:
        raise ValueError("lowpass needs at least two samples along axis 0")
    if not 0 < cutoff < rate / 2:
        raise ValueError(f"cutoff {cutoff} Hz must lie in (0, {rate / 2}) Hz (Nyquist of {rate} Hz)")
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    if nan not in ("raise", "interpolate", "keep"):
        raise ValueError(f"nan must be 'raise', 'interpolate' or 'keep', got {nan!r}")
    flat = x.reshape(x.shape[0], -1)
    holes = np.isnan(flat)
    if holes.any():
        if nan == "raise":
            k = int(np.flatnonzero(holes.any(axis=0))[0])
            i = int(np.flatnonzero(holes[:, k])[0])
            raise ValueError(f"NaN in column {k} at sample {i}: pass nan='interpolate' or 'keep'")
        flat = _interp_nan(flat)
    sos = np.asarray(butter(order, cutoff / (rate / 2), btype="low", output="sos"))
    padlen = 3 * (2 * len(sos) + 1)
    if flat.shape[0] <= padlen:
        raise ValueError(f"signal of {flat.shape[0]} samples is too short for an order-{order} filter (needs > {padlen})")
    out = sosfiltfilt(sos, flat, axis=0, padlen=padlen)
    if nan == "keep":
        out[holes] = np.nan
    return out.reshape(x.shape)


def reflect_pad(values: npt.ArrayLike, n: int) -> np.ndarray:
    """``values`` (m, ...) extended by ``n`` samples at each end by odd reflection about the end
    points (value and slope continue), as OpenSim's ``Storage::pad``; ``n`` < m."""
    x = np.asarray(values, dtype=np.float64)
    if not 0 <= n < x.shape[0]:
        raise ValueError(f"pad of {n} samples needs more than {n} samples, got {x.shape[0]}")
    if n == 0:
        return x.copy()
    return np.concatenate([2 * x[0] - x[n:0:-1], x, 2 * x[-1] - x[-2 : -n - 2 : -1]])


def butterworth3_zero_lag(values: npt.ArrayLike, step: float, cutoff: float) -> np.ndarray:
    """OpenSim's low-pass IIR (``Signal::LowpassIIR``) along axis 0: a 3rd-order Butterworth
    by the bilinear transform, run forward and then backward, each pass starting from the first
    three samples as they are. ``step`` s; ``cutoff`` Hz is lowered to 0.49 of the sampling rate
    where it would reach Nyquist, as OpenSim does."""
    x = np.asarray(values, dtype=np.float64)
    rate = 1.0 / step
    cutoff = min(cutoff, 0.49 * rate)
    wa = np.tan(np.pi * cutoff * step)
    wa2, wa3 = wa * wa, wa**3
    denom = (wa + 1.0) * (wa2 + wa + 1.0)
    a = np.array([1.0, 3.0, 3.0, 1.0]) * wa3 / denom
    b = np.array([(3 * wa3 + 2 * wa2 - 2 * wa - 3), (3 * wa3 - 2 * wa2 - 2 * wa + 3), (wa - 1) * (wa2 - wa + 1)]) / denom

    def once(s):
        out = s.copy()
        for i in range(3, s.shape[0]):
            out[i] = a[0] * s[i] + a[1] * s[i - 1] + a[2] * s[i - 2] + a[3] * s[i - 3] - b[0] * out[i - 1] - b[1] * out[i - 2] - b[2] * out[i - 3]
        return out

    return once(once(x)[::-1])[::-1].copy()


#: Winter's correction of the cut-off of a dual-pass second-order Butterworth (`winter_filtfilt`):
#: each pass runs at cutoff / 0.802 so that the two together are -3 dB at the cut-off.
WINTER_CORRECTION = 0.802


def _butter2_pass(t, x, f0, state=None):
    """One causal pass of a second-order Butterworth low-pass (cut-off f0 Hz) over samples
    x (n, k) at times t (n,), its state equation y'' = a (x - y) - b y' integrated per step with the
    trapezoidal rule. Starts at y = x, y' = 0 unless `state` = (t, x, y, yd) continues a previous
    pass (which it does only if t[0] > state t). Returns y, yd, ydd (n, k) and the final state."""
    a = (2 * np.pi * f0) ** 2
    b = np.sqrt(2.0) * 2 * np.pi * f0
    y, yd, ydd = np.zeros_like(x), np.zeros_like(x), np.zeros_like(x)
    for i in range(len(t)):
        if state is None or t[i] <= state[0]:
            y[i], yd[i], ydd[i] = x[i], 0.0, 0.0
        else:
            ts, xs, ys, yds = state
            h = t[i] - ts
            den = 4 + 2 * h * b + h * h * a
            u = (x[i] + xs) / 2
            y[i] = ((4 + 2 * h * b - h * h * a) * ys + 4 * h * yds + 2 * h * h * a * u) / den
            yd[i] = (-4 * h * a * ys + (4 - 2 * h * b - h * h * a) * yds + 4 * h * a * u) / den
            ydd[i] = (yd[i] - yds) / h
        state = (t[i], x[i], y[i], yd[i])
    return y, yd, ydd, state


def winter_filtfilt(t: npt.ArrayLike, x: npt.ArrayLike, cutoff: float = 6.0, correction: float = WINTER_CORRECTION, carry_state: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-lag low-pass and derivatives of samples x (n,) or (n, k) at times t (n,) s:
    a second-order Butterworth at `cutoff / correction` Hz run backward in time, then forward
    (Winter's dual pass, -3 dB at about `cutoff`). Returns (y, yd, ydd) with x's shape; the
    derivatives come from the forward pass (yd its state, ydd its difference quotient).

    `carry_state` (default, as the reference leg2d.m's persistent filter state): the forward pass
    does not restart at its first sample but continues the backward pass's final state across a
    first step of t[0] - (-t[0]) = 2 t[0] (when t[0] > 0); otherwise it starts at rest.

    Not `scipy.signal`: the trapezoidal rule on each (possibly uneven) step, without prewarping,
    and the carried start-up state are the reference's, which its results depend on."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    flat = x.reshape(len(t), -1)
    back, _, _, state = _butter2_pass(-t[::-1], flat[::-1], cutoff / correction)
    y, yd, ydd, _ = _butter2_pass(t, back[::-1], cutoff / correction, state if carry_state else None)
    return y.reshape(x.shape), yd.reshape(x.shape), ydd.reshape(x.shape)


def opensim_coordinate_filter(time: npt.ArrayLike, values: npt.ArrayLike, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """What OpenSim's InverseDynamicsTool does to coordinates before it splines them, for
    ``lowpass_cutoff_frequency_for_coordinates`` = ``cutoff`` Hz >= 0: pad half the samples at
    each end (`reflect_pad`, the time too) and filter (`butterworth3_zero_lag`).

    ``time`` (n,) s, uniformly sampled; ``values`` (n, k). **Returns** (padded time, filtered
    padded values): spline the padded signal (`natural_spline`) and evaluate it at the original
    times. **Raises:** ValueError for fewer than 4 samples or a step that varies by more than 1 %.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.shape[0] < 4:
        raise ValueError(f"the low-pass filter needs at least 4 samples, got {t.shape[0]}")
    steps = np.diff(t)
    if np.max(steps) > 1.01 * np.min(steps):
        raise ValueError(f"the low-pass filter needs a uniform time step; steps range from {np.min(steps):.6g} to {np.max(steps):.6g} s")
    n = t.shape[0] // 2
    padded_t = reflect_pad(t, n)
    return padded_t, butterworth3_zero_lag(reflect_pad(values, n), float(np.min(np.diff(padded_t))), cutoff)


def natural_spline(time: npt.ArrayLike, values: npt.ArrayLike, degree: int = 5) -> BSpline:
    """The interpolating natural spline of odd ``degree`` through (time, values) along axis 0
    (derivatives of orders (degree+1)/2 to degree-1 vanish at both ends), as OpenSim's
    ``GCVSpline`` with zero error variance: degree 5 for coordinates, 3 for external loads.
    **Returns** a `scipy.interpolate.BSpline`; ``spline(t, nu)`` gives the nu-th derivative."""
    from scipy.interpolate import make_interp_spline

    if degree % 2 != 1:
        raise ValueError(f"degree must be odd, got {degree}")
    time, y = np.asarray(time, dtype=np.float64), np.asarray(values, dtype=np.float64)
    half = (degree + 1) // 2
    zeros = np.zeros(y.shape[1:])
    ends = [(order, zeros) for order in range(half, degree)]
    if len(time) <= degree:
        raise ValueError(f"a degree-{degree} spline needs more than {degree} samples, got {len(time)}")
    return make_interp_spline(time, y, k=degree, bc_type=(ends, ends))


def time_grid(start: float, stop: float, rate: float) -> np.ndarray:
    """Uniform grid start, start + 1/rate, ... up to stop (inclusive within 1e-9 s)."""
    n = int(np.floor((stop - start) * rate + 1e-9)) + 1
    if n < 1:
        raise ValueError(f"empty grid from {start} to {stop} s")
    return start + np.arange(n) / rate


def common_time_grid(*times, rate: float) -> np.ndarray:
    """Uniform grid at ``rate`` Hz over the overlap of several time vectors."""
    start = max(float(np.asarray(t)[0]) for t in times)
    stop = min(float(np.asarray(t)[-1]) for t in times)
    if stop < start:
        raise ValueError("the time vectors do not overlap")
    return time_grid(start, stop, rate)


def resample(time: npt.ArrayLike, values: npt.ArrayLike, new_time: npt.ArrayLike, kind: str = "linear") -> np.ndarray:
    """Values (n, ...) at ``time`` (n,) s interpolated onto ``new_time`` (k,) s -> (k, ...).

    ``kind`` "linear" (NaN spreads only to the intervals next to it) or "cubic" (not-a-knot
    cubic spline; refuses NaN). ``new_time`` must lie within ``time``'s range.
    """
    t = np.asarray(time, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    tn = np.asarray(new_time, dtype=np.float64)
    if t.ndim != 1 or y.shape[0] != t.shape[0] or t.shape[0] < 2:
        raise ValueError(f"time (n,) with n >= 2 and values (n, ...) expected, got {t.shape} and {y.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("time must be strictly increasing")
    tol = 1e-9 * max(1.0, abs(t[-1]))
    if tn.size and (tn.min() < t[0] - tol or tn.max() > t[-1] + tol):
        raise ValueError(f"new_time [{tn.min()}, {tn.max()}] leaves the data range [{t[0]}, {t[-1]}]")
    tn = np.clip(tn, t[0], t[-1])
    if kind == "cubic":
        from scipy.interpolate import CubicSpline

        if np.isnan(y).any():
            raise ValueError("cubic resampling refuses NaN: fill or use kind='linear'")
        return CubicSpline(t, y, axis=0)(tn)
    if kind != "linear":
        raise ValueError(f"kind must be 'linear' or 'cubic', got {kind!r}")
    i = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, t.shape[0] - 2)
    w = ((tn - t[i]) / (t[i + 1] - t[i])).reshape((-1,) + (1,) * (y.ndim - 1))
    lo, hi = y[i], y[i + 1]
    out = np.where(w == 0, lo, np.where(w == 1, hi, (1 - w) * lo + w * hi))
    return out


@dataclass(frozen=True, eq=False)
class GaitEvents:
    """Heel strikes and toe-offs (s) of one foot from its vertical force."""

    heel_strikes: np.ndarray
    toe_offs: np.ndarray
    threshold: float
    min_duration: float


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index runs where mask is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return [(int(a), int(b)) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def gait_events(time: npt.ArrayLike, vertical_force: npt.ArrayLike, threshold: float = 20.0, min_duration: float = 0.1, *, interpolate: bool = True) -> GaitEvents:
    """Heel strikes (force rises above ``threshold`` N) and toe-offs (falls below it).

    Contact is force > threshold. Gaps in contact shorter than ``min_duration`` s are closed,
    then contacts shorter than ``min_duration`` are dropped, except those cut by the file's
    ends (their length is unknown). A contact under way at the first sample gives no heel
    strike, one under way at the last sample no toe-off.
    Event times are interpolated linearly between the two samples that bracket the threshold
    (``interpolate=False``: the first sample above, resp. the first sample below).
    """
    t = np.asarray(time, dtype=np.float64)
    f = np.asarray(vertical_force, dtype=np.float64)
    if t.ndim != 1 or f.shape != t.shape:
        raise ValueError(f"time and vertical_force must be (n,), got {t.shape} and {f.shape}")
    if np.isnan(f).any():
        raise ValueError("vertical force has NaN: fill it before detecting events")
    on = f > threshold
    runs = _runs(on)
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and t[a] - t[merged[-1][1] - 1] < min_duration:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    n = t.shape[0]
    runs = [(a, b) for a, b in merged if a == 0 or b == n or t[b - 1] - t[a] >= min_duration]

    def cross(i: int, j: int) -> float:  # threshold crossed between samples i and j = i + 1
        if not interpolate:
            return float(t[j])
        return float(t[i] + (threshold - f[i]) / (f[j] - f[i]) * (t[j] - t[i]))

    hs = [cross(a - 1, a) for a, b in runs if a > 0]
    to = [cross(b - 1, b) for a, b in runs if b < n]
    return GaitEvents(np.array(hs), np.array(to), float(threshold), float(min_duration))


def strides(heel_strikes: npt.ArrayLike) -> list[tuple[float, float]]:
    """(start, end) times of the strides between successive heel strikes."""
    hs = np.asarray(heel_strikes, dtype=np.float64)
    return [(float(a), float(b)) for a, b in zip(hs[:-1], hs[1:])]


def cut_strides(time: npt.ArrayLike, values: npt.ArrayLike, heel_strikes: npt.ArrayLike) -> list[tuple[np.ndarray, np.ndarray]]:
    """The samples of each stride: list of (time (k,), values (k, ...)) with start <= t <= end."""
    t = np.asarray(time, dtype=np.float64)
    y = np.asarray(values)
    out = []
    for a, b in strides(heel_strikes):
        sel = (t >= a) & (t <= b)
        out.append((t[sel], y[sel]))
    return out


def normalise_stride(time: npt.ArrayLike, values: npt.ArrayLike, start: float, end: float, n_points: int = 101, kind: str = "linear") -> np.ndarray:
    """Values (n, ...) resampled onto 0..100 % of the stride [start, end]: (n_points, ...)."""
    if not end > start:
        raise ValueError(f"stride end {end} must follow its start {start}")
    return resample(time, values, np.linspace(start, end, n_points), kind=kind)


def normalise_strides(time: npt.ArrayLike, values: npt.ArrayLike, heel_strikes: npt.ArrayLike, n_points: int = 101, kind: str = "linear") -> tuple[np.ndarray, np.ndarray]:
    """Every stride on 0..100 %: (percent (n_points,), values (nstrides, n_points, ...))."""
    percent = np.linspace(0.0, 100.0, n_points)
    y = np.asarray(values, dtype=np.float64)
    cycles = [normalise_stride(time, y, a, b, n_points, kind) for a, b in strides(heel_strikes)]
    if not cycles:
        return percent, np.empty((0, n_points) + y.shape[1:])
    return percent, np.stack(cycles)


def mask_cop(cop: npt.ArrayLike, vertical_force: npt.ArrayLike, threshold: float = 20.0) -> np.ndarray:
    """Centre of pressure (n, ...) with NaN where |vertical force| (n,) < ``threshold`` N."""
    c = np.array(cop, dtype=np.float64)
    f = np.asarray(vertical_force, dtype=np.float64)
    if f.shape != c.shape[:1]:
        raise ValueError(f"vertical_force must be ({c.shape[0]},), got {f.shape}")
    low = ~(np.abs(f) >= threshold)
    c[low] = np.nan
    return c


def stride_knee_flexion(trial: PlanarGaitTrial, cutoff: float = 6.0, markers: Sequence[str] = ("RGTRO", "RLEK", "RLM")) -> tuple[np.ndarray, np.ndarray]:
    """Knee flexion over the first full stride of a planar trial (a `PlanarGaitTrial`, e.g. the
    CSU one): (t (n,) s from the first heel strike, flexion (n,) rad), heel strike to heel strike
    from the vertical force, flexion = angle of the thigh marker line (hip -> knee) minus that of
    the shank line (knee -> ankle), markers low-pass filtered at `cutoff` Hz, gaps interpolated."""
    rate = 1.0 / float(np.median(np.diff(trial.time)))
    hip, knee, ankle = (lowpass(trial.marker(m), rate, cutoff, nan="interpolate") for m in markers)
    line = lambda a, b: np.unwrap(np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0]))
    flexion = line(hip, knee) - line(knee, ankle)
    hs = gait_events(trial.time, trial.force[:, 1]).heel_strikes
    keep = (trial.time >= hs[0]) & (trial.time <= hs[1])
    t = trial.time[keep]
    return np.round(t - t[0], 9), flexion[keep]
