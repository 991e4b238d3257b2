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


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def fmi(request) -> int:
    """The FMI edition under test: every test that takes ``fmi`` runs on FMI 2.0 and on FMI 3.0."""
    return request.param


@pytest.fixture
def edition(fmi, fmu_dir):
    """The same as ``fmi``, with the folder of that edition's nine FMUs: ``edition.fmi`` (2 or 3) and
    ``edition.dir`` (FMI 2.0 in ``fmu_dir``, FMI 3.0 in ``fmu_dir/fmi3``)."""
    from types import SimpleNamespace

    return SimpleNamespace(fmi=fmi, dir=fmu_dir / "fmi3" if fmi == 3 else fmu_dir)
