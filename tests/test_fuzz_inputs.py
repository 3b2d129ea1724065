"""The input fuzz harness (benchmarks/fuzz_inputs.py) on a reduced, seeded sample: no variant may
end unclear (traceback, message without file and line or field) or silent (accepted with a
changed or non-finite result and no warning)."""

import importlib.util
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "datasets"


@pytest.mark.slow
@pytest.mark.skipif(not (SHARED / "opensim-subject01").is_dir(), reason="the shared gait files (../shared/datasets) are absent")
def test_fuzz_inputs_has_no_unclear_or_silent_outcome(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("fuzz_inputs", ROOT / "benchmarks" / "fuzz_inputs.py")
    fuzz = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fuzz)
    code = fuzz.main(["--count", "200", "--cli", "8", "--subprocess", "2", "--seed", "1"])
    summary = json.loads(capsys.readouterr().out)
    assert summary["counts"]["total"] >= 200
    assert summary["counts"]["unclear"] == 0 and summary["counts"]["silent"] == 0, summary["unclear_and_silent"]
    assert code == 0
