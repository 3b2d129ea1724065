"""Process-wide JAX settings that jaxmbd offers but never applies on import."""

import warnings

import jax


def use_synchronous_cpu_dispatch(enable: bool = True) -> None:
    """Run JAX computations on the CPU synchronously (`jax_cpu_enable_async_dispatch = False`),
    or with JAX's default asynchronous dispatch again for `enable=False`.

    An opt-in escape hatch that jaxmbd itself no longer applies. It was set on `import jaxmbd`
    (commit 2e4c174) against an intermittent hang of XLA's CPU thread pool on repeated
    kinematic analyses (JAX issue #25861); the hang was seen again with it in place (the gait7
    stride tests were moved to the slow set, 9ccdf30) and went away when the analyses stopped
    calling LAPACK (3d6b714: pivoted elimination in `_square.py`, Jacobi singular values in
    `_svd.py`). A rare deadlock cannot be reproduced on demand, so no test shows whether
    synchronous dispatch still helps; nothing in jaxmbd (library or command line) calls this,
    and the environment variable `JAXMBD_CPU_ASYNC_DISPATCH` that used to opt out is gone. Try
    it in your own program if it hangs with the CPU idle inside a vmapped computation that
    calls LAPACK (`jnp.linalg.solve`, `svd`, `eigh` under `vmap`, such as the
    `singularity_margin` objective of `jaxmbd.fitting.sweep.optimize`).

    The setting is read when JAX creates its CPU client, at the first JAX computation of the
    process; `import jaxmbd` computes nothing, so call this after the import and before any
    array is made. Called later it changes the configuration value but not the running client,
    and warns.

    **Arguments:**

    - `enable`: `True` for synchronous dispatch, `False` for JAX's default.
    """
    jax.config.update("jax_cpu_enable_async_dispatch", not enable)
    if _backends_started():
        warnings.warn(
            "use_synchronous_cpu_dispatch: JAX's CPU client already exists and keeps its dispatch "
            "mode; call this before the first JAX computation of the process",
            RuntimeWarning,
            stacklevel=2,
        )


def _backends_started() -> bool:
    """Whether JAX has created its clients (private JAX API; False if it is gone)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):
        return False
