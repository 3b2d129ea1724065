"""OpenSim's functions of a coordinate, evaluated on NumPy arrays of any shape:
`evaluate(function, x)` for a `jaxmbd.datasets.osim.OsimFunction`.

SimmSpline (and NaturalCubicSpline, which OpenSim 4 reads as a SimmSpline) is the cubic spline
of Forsythe, Malcolm and Moler (end conditions: the third derivative at each end matches that of
the cubic through the four end knots), extended linearly with the end slope beyond the knots;
PiecewiseLinearFunction extends its end segments; PiecewiseConstantFunction holds the value of
the knot at or below x. These match OpenSim 4.6's `calcValue` (tests/biomechanics/test_opensim_model.py).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np


if TYPE_CHECKING:  # osim.py imports this module for OsimJoint.translation: no import circle
    from .osim import OsimFunction


def fmm_coefficients(x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(b, c, d) (n,) of the Forsythe-Malcolm-Moler spline through (x, y): on [x_i, x_i+1],
    s = y_i + b_i h + c_i h^2 + d_i h^3 with h = x - x_i."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    n = x.size
    b, c, d = np.zeros(n), np.zeros(n), np.zeros(n)
    if n < 2:
        return b, c, d
    if n < 3:
        b[:] = (y[1] - y[0]) / (x[1] - x[0])
        return b, c, d
    last = n - 1
    d[0] = x[1] - x[0]
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, last):
        d[i] = x[i + 1] - x[i]
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    b[0], b[last] = -d[0], -d[last - 1]
    c[0] = c[last] = 0.0
    if n > 3:
        c[0] = c[2] / (x[3] - x[1]) - c[1] / (x[2] - x[0])
        c[last] = c[last - 1] / (x[last] - x[last - 2]) - c[last - 2] / (x[last - 1] - x[last - 3])
        c[0] = c[0] * d[0] ** 2 / (x[3] - x[0])
        c[last] = -c[last] * d[last - 1] ** 2 / (x[last] - x[last - 3])
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[last] /= b[last]
    for i in range(last - 1, -1, -1):
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    b[last] = (y[last] - y[last - 1]) / d[last - 1] + d[last - 1] * (c[last - 1] + 2.0 * c[last])
    for i in range(last):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[last] *= 3.0
    d[last] = d[last - 1]
    return b, c, d


@functools.cache
def _spline_table(f: OsimFunction):
    """(x, y, b, c, d) of a SimmSpline (NumPy), computed once per function."""
    x, y = np.asarray(f.values["x"], float), np.asarray(f.values["y"], float)
    return (x, y, *fmm_coefficients(x, y))


def _spline(f: OsimFunction, x):
    knots, values, b, c, d = _spline_table(f)
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, knots.size - 1)
    h = x - knots[i]
    inside = values[i] + h * (b[i] + h * (c[i] + h * d[i]))
    below = values[0] + b[0] * (x - knots[0])
    above = values[-1] + b[-1] * (x - knots[-1])
    return np.where(x < knots[0], below, np.where(x > knots[-1], above, inside))


def _piecewise_linear(f: OsimFunction, x):
    knots, values = np.asarray(f.values["x"]), np.asarray(f.values["y"])
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, knots.size - 2)
    slope = (values[1:] - values[:-1]) / (knots[1:] - knots[:-1])
    return values[i] + slope[i] * (x - knots[i])


def _piecewise_constant(f: OsimFunction, x):
    knots, values = np.asarray(f.values["x"]), np.asarray(f.values["y"])
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, knots.size - 1)
    return values[i]


def evaluate(f: OsimFunction, x):
    """f(x) for a scalar or array x (NumPy, same shape as x)."""
    x = np.asarray(x, dtype=float)
    v = f.values
    if f.kind == "Constant":
        return np.full_like(x, v["value"])
    if f.kind == "LinearFunction":
        slope, intercept = np.asarray(v["coefficients"])
        return slope * x + intercept
    if f.kind == "PolynomialFunction":
        return np.polyval(np.asarray(v["coefficients"]), x)
    if f.kind == "Sine":
        return v["amplitude"] * np.sin(v["omega"] * x + v["phase"]) + v["offset"]
    if f.kind == "MultiplierFunction":
        assert f.inner is not None
        return v["scale"] * evaluate(f.inner, x)
    if f.kind in ("SimmSpline", "NaturalCubicSpline"):
        return _spline(f, x)
    if f.kind == "PiecewiseLinearFunction":
        return _piecewise_linear(f, x)
    if f.kind == "PiecewiseConstantFunction":
        return _piecewise_constant(f, x)
    raise ValueError(f"{f.path}: cannot evaluate a {f.kind}")  # the reader refuses other kinds
