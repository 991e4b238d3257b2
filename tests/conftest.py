"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    import build_fmus

    dest = tmp_path_factory.mktemp("fmus")
    assert build_fmus.main(["--dest", str(dest), "--quiet"]) == 0
    return dest
