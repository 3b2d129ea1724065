"""jaxmbd.fitting: parameter identification and design sweeps (installed as `jaxmbd.fitting`)."""
