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


@pytest.fixture(scope="session", autouse=True)
def _session_tmpdir(tmp_path_factory):
    """Everything the tests and their child processes put in the temporary directory (FMPy's extractions
    by the host scripts, peers' unpacked archives) goes into a folder under pytest's own base folder, which
    pytest prunes, instead of the machine's /tmp."""
    import os
    import tempfile

    folder = tmp_path_factory.mktemp("tmpdir")
    old_env, old_tempdir = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = str(folder)
    tempfile.tempdir = str(folder)
    yield folder
    tempfile.tempdir = old_tempdir
    if old_env is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = old_env
