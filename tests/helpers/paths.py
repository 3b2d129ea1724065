"""Paths the tests read: the repository and the shared gait data beside it (`../shared/datasets`).

Tests that need the shared data skip with the one reason `SHARED_ABSENT` when the folder is
absent (mark `needs_shared`, or the `shared_datasets` fixture of `tests/conftest.py`).
"""

import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "datasets"
SUBJECT01 = SHARED / "opensim-subject01"
CSU = SHARED / "csu-gait2d-subject7"
OPENSIM_MODELS = SHARED / "opensim-models"
MOCO_2D = SHARED / "opensim-moco-2d"

SHARED_ABSENT = "the shared gait data (../shared/datasets, see its README) are absent"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=SHARED_ABSENT)
