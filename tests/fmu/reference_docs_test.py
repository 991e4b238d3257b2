"""The generated FMU reference (docs/fmus/, documentation/index.html in every FMU) and the docs' links."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from components.adapters import FMU_NAMES
from components.adapters.reference import page, pages, to_html

ROOT = Path(__file__).resolve().parents[2]


def test_committed_reference_pages_equal_the_generated_ones():
    """`python build_fmus.py --docs` was run after the last change of an adapter, a physics docstring or a
    parameter file: every page equals its regeneration exactly, and no stale page is left."""
    generated = pages()
    folder = ROOT / "docs" / "fmus"
    committed = {p.name: p.read_text(encoding="utf-8") for p in folder.glob("*.md")}
    assert set(committed) == set(generated), "run: python build_fmus.py --docs"
    for name, text in generated.items():
        assert committed[name] == text, f"docs/fmus/{name} is stale: run python build_fmus.py --docs"


def test_every_fmu_carries_its_page(fmu_dir, fmi):
    folder = fmu_dir / "fmi3" if fmi == 3 else fmu_dir
    for name in FMU_NAMES:
        with zipfile.ZipFile(folder / f"{name}.fmu") as z:
            assert z.read("documentation/index.html").decode("utf-8") == to_html(page(name), name)


def test_every_page_lists_every_variable_with_its_unit():
    from components.adapters.reference import _adapter

    for name in FMU_NAMES:
        cls, text = _adapter(name), page(name)
        for spec in cls.PARAMETERS:
            assert f"| `{spec.name}` | {spec.unit or '-'} |" in text, (name, spec.name)
        for var in (*cls.INPUTS, *cls.OUTPUTS):
            assert f"| `{var.name}` | {var.unit or '-'} |" in text, (name, var.name)


def markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


@pytest.mark.parametrize("doc", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(doc):
    """Every relative link of the README and docs/ names a file of the repository (no file outside it)."""
    text = doc.read_text(encoding="utf-8")
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (doc.parent / target.split("#")[0]).resolve()
        assert path.exists(), f"{doc.relative_to(ROOT)} links to {target}, which does not exist"
        assert ROOT in path.parents or path == ROOT, f"{doc.relative_to(ROOT)} links outside the repository: {target}"
