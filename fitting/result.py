"""The outcome of a fit: values with start values, standard errors, history and files."""

import dataclasses
import json
import math
import os
import pathlib

import numpy as np

from jaxmbd.files import figure, save_figure, write_atomic, write_csv


@dataclasses.dataclass
class FitResult:
    """Fitted parameters and how the fit went.

    - `names`, `units`: (p,) scalar parameter names and units.
    - `initial`, `values`, `stderr`: {name: float} physical start values, fitted values and
      standard errors (nan where no residual Jacobian was available).
    - `z`: (p,) fitted unconstrained vector (what `ParameterSet.apply` takes).
    - `correlation`: (p, p) parameter correlation matrix.
    - `history`: one {"iteration", "loss", ...} per iteration; loss = 0.5 |r|^2 for least squares.
    - `status`: "converged", "max_iter" or "diverged"; `message` says why it stopped.
    - `identifiability`: warnings naming combinations the data cannot tell apart.
    - `residuals`: (n,) final residual vector (empty for `minimize` without residuals).
    """

    names: tuple
    units: tuple
    initial: dict
    values: dict
    stderr: dict
    z: np.ndarray
    correlation: np.ndarray
    history: list
    status: str
    message: str
    identifiability: tuple = ()
    residuals: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def loss(self) -> float:
        return float(self.history[-1]["loss"]) if self.history else math.nan

    def table(self) -> str:
        """Plain-text table: parameter, initial, fitted, standard error, unit."""
        rows = [("parameter", "initial", "fitted", "std. error", "unit")]
        for n, u in zip(self.names, self.units):
            rows.append((n, f"{self.initial[n]:.6g}", f"{self.values[n]:.6g}", f"{self.stderr[n]:.3g}", u))
        widths = [max(len(r[k]) for r in rows) for k in range(5)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready summary (the content of fit_result.json)."""
        return {
            "status": self.status,
            "message": self.message,
            "loss": self.loss,
            "iterations": len(self.history),
            "parameters": [
                {"name": n, "unit": u, "initial": self.initial[n], "fitted": self.values[n], "stderr": self.stderr[n]}
                for n, u in zip(self.names, self.units)
            ],
            "correlation": np.asarray(self.correlation).tolist(),
            "identifiability": list(self.identifiability),
        }

    def write(self, folder: str | os.PathLike[str]) -> pathlib.Path:
        """Write fit_result.json, parameters.csv, history.csv, loss.png and correlation.png,
        each atomically (`jaxmbd.files`)."""
        folder = pathlib.Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        write_atomic(folder / "fit_result.json", json.dumps(_finite(self.to_dict()), indent=2) + "\n")
        parameters = [[n, u, repr(self.initial[n]), repr(self.values[n]), repr(self.stderr[n])] for n, u in zip(self.names, self.units)]
        write_csv(folder / "parameters.csv", ["parameter", "unit", "initial", "fitted", "stderr"], parameters)
        history = [[h["iteration"], repr(float(h["loss"]))] for h in self.history]
        write_csv(folder / "history.csv", ["iteration", "loss"], history)
        plot_loss(self, folder / "loss.png")
        plot_correlation(self, folder / "correlation.png")
        return folder


def _finite(obj):
    """NaN and infinities as None, so that the JSON is standard."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def plot_loss(result: FitResult, path):
    fig, ax = figure((5, 3.5))
    loss = [h["loss"] for h in result.history]
    ax.semilogy([h["iteration"] for h in result.history], loss, marker=".")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss")
    ax.set_title(f"fit: {result.status}")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def plot_correlation(result: FitResult, path):
    p = len(result.names)
    fig, ax = figure((1.2 + 0.55 * p, 0.8 + 0.5 * p))
    image = ax.imshow(np.asarray(result.correlation), vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(p), result.names, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(p), result.names, fontsize=7)
    for i in range(p):
        for j in range(p):
            ax.text(j, i, f"{result.correlation[i][j]:.2f}", ha="center", va="center", fontsize=6)
    fig.colorbar(image, ax=ax, label="correlation")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
