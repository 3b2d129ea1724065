"""A command-line fit interrupted as Ctrl-C would interrupt it, after a given durable write."""

from jaxmbd import cli
from jaxmbd.fitting import optimize


def run_interrupted(argv, monkeypatch, after_writes):
    """`jaxmbd` `argv` with KeyboardInterrupt raised right after its `after_writes`-th
    `optimize.write_atomic` call (a checkpoint or result file, each complete on disk); returns
    the exit code (130 for an interrupted fit)."""
    real, calls = optimize.write_atomic, []

    def write(path, data):
        real(path, data)
        calls.append(path)
        if len(calls) == after_writes:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(optimize, "write_atomic", write)
        return cli.main(argv)
