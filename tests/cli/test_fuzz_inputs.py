"""The fuzz harnesses: benchmarks/fuzz_inputs.py on a reduced, seeded sample and
benchmarks/fuzz_engine.py whole. No case may end unclear (traceback, message without file and
line or field or argument) or silent (accepted with a changed or non-finite result and no
warning, or status 0 where a failure or warning was due)."""

import json

import pytest

from helpers import load_script
from helpers.paths import needs_shared


@pytest.mark.slow
@needs_shared
def test_fuzz_inputs_has_no_unclear_or_silent_outcome(tmp_path, capsys):
    code = _benchmark("fuzz_inputs").main(["--count", "200", "--cli", "8", "--subprocess", "2", "--seed", "1"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["counts"]["total"] >= 200
    assert summary["counts"]["unclear"] == 0 and summary["counts"]["silent"] == 0, summary["unclear_and_silent"]
    assert code == 0


@pytest.mark.slow
def test_fuzz_engine_has_no_unclear_or_silent_outcome(capsys):
    """benchmarks/fuzz_engine.py: bad arguments, model values, stiff numerics and command lines."""
    code = _benchmark("fuzz_engine").main([])
    summary = json.loads(capsys.readouterr().out)
    assert summary["counts"]["total"] >= 80
    assert summary["counts"]["unclear"] == 0 and summary["counts"]["silent"] == 0, summary["unclear_and_silent"]
    assert code == 0


def _benchmark(name):
    return load_script(f"benchmarks/{name}.py", name)
