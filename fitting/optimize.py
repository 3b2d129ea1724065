"""Optimisers over a `ParameterSet`: Levenberg-Marquardt for least squares, optax for a scalar
loss. Both run their iterations on the host around jitted residual, Jacobian and gradient
functions, so that every iteration can show progress, write a checkpoint and be resumed.

Checkpoints (`out/checkpoint.json`, plus `out/optimizer_state.npz` for optax) are written after
every iteration, atomically; `resume=True` continues from them with the same parameter set.
A non-finite or exploding loss stops the fit with status "diverged" and keeps the best point.
"""

import collections
import json
import math
import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from .params import ParameterSet
from .result import FitResult
from .uncertainty import uncertainty

CHECKPOINT = "checkpoint.json"
OPTIMIZER_STATE = "optimizer_state.npz"
# a loss this many times the best one counts as divergence
EXPLODING = 1e6


def _write_atomic(path: pathlib.Path, text: str):
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _save(out, state: dict):
    if out is not None:
        out = pathlib.Path(out)
        out.mkdir(parents=True, exist_ok=True)
        _write_atomic(out / CHECKPOINT, json.dumps(state))


def _load(out, params: ParameterSet, method: str):
    path = pathlib.Path(out) / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no checkpoint to resume from")
    state = json.loads(path.read_text())
    if state.get("method") != method or list(state.get("names", [])) != list(params.names):
        raise ValueError(
            f"{path}: checkpoint of a {state.get('method')} fit of {state.get('names')}, not of this "
            f"{method} fit of {list(params.names)}"
        )
    return state


def _physical_jacobian(params: ParameterSet, z, jac_z):
    """d residuals / d physical values from d residuals / d z (the transforms are elementwise)."""
    dvdz = np.asarray(jax.jacfwd(lambda z: jnp.stack(list(params.values(z).values())))(jnp.asarray(z)))
    slope = np.diagonal(dvdz)
    # a log or softplus parameter driven to 0 has no slope left: keep the Jacobian finite
    return np.asarray(jac_z) / np.where(slope == 0, np.finfo(float).tiny, slope)[None, :]


def _result(params, z, history, status, message, residuals=None, jac_z=None, data_rows=None) -> FitResult:
    values = {k: float(v) for k, v in params.values(jnp.asarray(z)).items()}
    p = len(params)
    if jac_z is not None and residuals is not None:
        unc = uncertainty(_physical_jacobian(params, z, jac_z), residuals, list(values.values()), params.names, data_rows, params.scales(jnp.asarray(z)))
        stderr, corr, warnings = dict(zip(params.names, map(float, unc.stderr))), unc.correlation, unc.warnings
    else:
        stderr, corr, warnings = {n: math.nan for n in params.names}, np.full((p, p), np.nan), ()
    return FitResult(
        names=params.names,
        units=params.units,
        initial=params.initial_values(),
        values=values,
        stderr=stderr,
        z=np.asarray(z),
        correlation=corr,
        history=history,
        status=status,
        message=message,
        identifiability=warnings,
        residuals=np.zeros(0) if residuals is None else np.asarray(residuals),
    )


# Compiled Jacobians of the most recent residual functions, so that repeated fits with new
# `args` (data) reuse them.
_JACOBIANS = collections.OrderedDict()
_JACOBIANS_KEPT = 8


def _jacobian(residuals, mode):
    key = (residuals, mode)
    if key not in _JACOBIANS:
        _JACOBIANS[key] = jax.jit(jax.jacfwd(residuals) if mode == "forward" else jax.jacrev(residuals))
        while len(_JACOBIANS) > _JACOBIANS_KEPT:
            _JACOBIANS.popitem(last=False)
    return _JACOBIANS[key]


def least_squares(residuals, params: ParameterSet, *, args=(), z0=None, max_iter=100, tol=1e-10, out=None, resume=False, progress=True, jacobian="forward", data_rows=None):
    """Minimise 0.5 |residuals(z)|^2 by Levenberg-Marquardt (Nielsen's damping update).

    **Arguments:**
    - `residuals`: z (p,) -> (n,) jnp vector; jit-compiled here unless it already is. Priors are not added: concatenate
      `params.prior_residuals(z)` where wanted.
    - `params`: the `ParameterSet`; `z0` overrides its start vector.
    - `max_iter`; `tol`: stop when the relative decrease of the loss and the step (relative to z)
      both fall below it, or the gradient is below tol * (1 + loss).
    - `out`: folder for checkpoints; `resume`: continue from `out`'s checkpoint.
    - `jacobian`: "forward" (jacfwd, best for few parameters) or "reverse" (jacrev).
    - `data_rows`: how many leading residuals are data (the rest priors), for the
      identifiability report (see `uncertainty`).

    **Returns:** `FitResult` with standard errors and identifiability warnings from the
    Jacobian at the optimum.
    """
    compiled = residuals if hasattr(residuals, "lower") else jax.jit(residuals)
    jacobian_of = _jacobian(residuals, jacobian)
    fn = lambda z: compiled(z, *args)
    jac_fn = lambda z: jacobian_of(z, *args)
    if resume:
        state = _load(out, params, "levenberg-marquardt")
        z, mu, nu, history = np.asarray(state["z"]), state["mu"], state["nu"], state["history"]
        if state.get("status") == "converged":
            r = np.asarray(fn(jnp.asarray(z)))
            return _result(params, z, history, "converged", state["message"], r, np.asarray(jac_fn(jnp.asarray(z))), data_rows)
    else:
        z = np.asarray(params.z0 if z0 is None else z0, float)
        mu, nu, history = None, 2.0, []
    r = np.asarray(fn(jnp.asarray(z)))
    loss = 0.5 * float(r @ r)
    if not math.isfinite(loss):
        return _result(params, z, history, "diverged", f"the loss is not finite at the start point ({loss})")
    J = np.asarray(jac_fn(jnp.asarray(z)))
    if mu is None:
        mu = 1e-3 * float(np.max(np.diag(J.T @ J), initial=1.0))
    status, message = "max_iter", f"stopped after {max_iter} iterations"
    bar = tqdm(total=max_iter, initial=len(history), desc="least squares", disable=not progress, leave=False)
    while len(history) < max_iter:
        g = J.T @ r
        if np.max(np.abs(g)) <= tol * (1.0 + loss):
            status, message = "converged", "gradient below tolerance"
            break
        A = J.T @ J
        step = np.linalg.solve(A + mu * np.diag(np.maximum(np.diag(A), 1e-12)), -g)
        z_new = z + step
        r_new = np.asarray(fn(jnp.asarray(z_new)))
        loss_new = 0.5 * float(r_new @ r_new)
        predicted = -(g @ step) - 0.5 * step @ A @ step
        rho = (loss - loss_new) / predicted if predicted > 0 else -1.0
        accepted = math.isfinite(loss_new) and rho > 0
        if accepted:
            decrease = (loss - loss_new) / max(loss, 1e-300)
            small_step = np.linalg.norm(step) <= tol * (np.linalg.norm(z) + tol)
            z, r, loss = z_new, r_new, loss_new
            J = np.asarray(jac_fn(jnp.asarray(z)))
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
        else:
            mu *= nu
            nu *= 2.0
        history.append({"iteration": len(history) + 1, "loss": loss, "damping": mu, "accepted": bool(accepted)})
        _save(out, {"method": "levenberg-marquardt", "names": list(params.names), "z": z.tolist(), "mu": mu, "nu": nu, "history": history})
        bar.update(1)
        bar.set_postfix(loss=f"{loss:.4g}")
        if accepted and decrease < tol and small_step:
            status, message = "converged", "relative decrease of the loss and step below tolerance"
            break
        if not accepted and mu > 1e16:
            status = "converged" if math.isfinite(loss_new) else "diverged"
            message = "no step decreases the loss (damping exhausted)" if status == "converged" else (
                f"the loss is not finite near the best point ({loss_new}); kept the best point"
            )
            break
    bar.close()
    _save(out, {"method": "levenberg-marquardt", "names": list(params.names), "z": z.tolist(), "mu": mu, "nu": nu, "history": history, "status": status, "message": message})
    return _result(params, z, history, status, message, r, J, data_rows)


def minimize(loss, params: ParameterSet, *, optimizer="adam", steps=500, learning_rate=1e-2, tol=1e-12, residuals=None, z0=None, out=None, resume=False, progress=True):
    """Minimise a scalar loss(z) with optax: "adam" (cosine-decayed learning rate) or "lbfgs"
    (with optax's zoom line search).

    Stops after `steps`, when the loss changes by less than `tol` (relative) over 10 iterations,
    or with status "diverged" on a non-finite or exploding loss, keeping the best point.
    `residuals` (optional, z -> (n,)) gives standard errors and identifiability at the end.
    Checkpoints and `resume` as in `least_squares` (the optimiser state is saved too).
    """
    if optimizer == "adam":
        opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.01))
    elif optimizer == "lbfgs":
        opt = optax.lbfgs()
    else:
        raise ValueError(f"unknown optimizer {optimizer!r}; use 'adam' or 'lbfgs'")
    value_and_grad = optax.value_and_grad_from_state(loss) if optimizer == "lbfgs" else jax.value_and_grad(loss)

    @jax.jit
    def step(z, state):
        if optimizer == "lbfgs":
            value, grad = value_and_grad(z, state=state)
            updates, state = opt.update(grad, state, z, value=value, grad=grad, value_fn=loss)
        else:
            value, grad = value_and_grad(z)
            updates, state = opt.update(grad, state, z)
        return optax.apply_updates(z, updates), state, value

    z = jnp.asarray(params.z0 if z0 is None else z0, float)
    state = opt.init(z)
    history, best_z, best = [], np.asarray(z), math.inf
    if resume:
        saved = _load(out, params, f"optax-{optimizer}")
        z, history, best_z, best = jnp.asarray(saved["z"]), saved["history"], np.asarray(saved["best_z"]), saved["best"]
        leaves = np.load(pathlib.Path(out) / OPTIMIZER_STATE)
        treedef = jax.tree.structure(state)
        state = jax.tree.unflatten(treedef, [jnp.asarray(leaves[f"leaf{i}"]) for i in range(treedef.num_leaves)])
    status, message = "max_iter", f"stopped after {steps} iterations"
    bar = tqdm(total=steps, initial=len(history), desc=optimizer, disable=not progress, leave=False)
    while len(history) < steps:
        z_new, state_new, value = step(z, state)
        value = float(value)
        if not math.isfinite(value) or (math.isfinite(best) and value > EXPLODING * max(best, 1e-300)):
            status, message = "diverged", f"the loss became {value} at iteration {len(history) + 1}; kept the best point"
            break
        if value < best:
            best, best_z = value, np.asarray(z)
        history.append({"iteration": len(history) + 1, "loss": value})
        z, state = z_new, state_new
        if out is not None:
            _save(out, {"method": f"optax-{optimizer}", "names": list(params.names), "z": np.asarray(z).tolist(), "history": history, "best_z": best_z.tolist(), "best": best})
            leaves = jax.tree.leaves(state)
            np.savez(pathlib.Path(out) / OPTIMIZER_STATE, **{f"leaf{i}": np.asarray(v) for i, v in enumerate(leaves)})
        bar.update(1)
        bar.set_postfix(loss=f"{value:.4g}")
        if len(history) > 10 and abs(history[-11]["loss"] - value) <= tol * max(abs(value), 1e-300):
            status, message = "converged", "loss change over 10 iterations below tolerance"
            break
    bar.close()
    final = float(loss(jnp.asarray(z)))
    if status != "diverged" and math.isfinite(final) and final < best:
        best, best_z = final, np.asarray(z)
    r = jac = None
    if residuals is not None:
        r = np.asarray(jax.jit(residuals)(jnp.asarray(best_z)))
        jac = np.asarray(jax.jit(jax.jacfwd(residuals))(jnp.asarray(best_z)))
    return _result(params, best_z, history, status, message, r, jac)
