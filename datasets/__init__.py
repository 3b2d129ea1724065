"""jaxmbd.datasets: gait data access (installed as `jaxmbd.datasets`)."""
