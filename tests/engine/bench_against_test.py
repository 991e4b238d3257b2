"""bench --sweep --against: another revision's study throughput, pair by pair."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.model import ScenarioError
from scenarios.tools import bench_against

REPO = Path(__file__).resolve().parents[2]
HAS_GIT = shutil.which("git") is not None and (REPO / ".git").exists()

PRINTED = """serial_0.02s_runs_in_this_process: runs_per_s=111.14
sweep_200_runs_of_0.02s_1_workers: runs_per_s=90.47 per_serial=0.81 wall_s=2.2 worker_rss_growth_mb=0.4
sweep_200_runs_of_0.02s_2_workers: runs_per_s=148.53 per_serial=1.34 wall_s=1.3 worker_rss_growth_mb=0.3
sweep_speedup_2_vs_1_workers: 1.64
"""


def test_the_rates_are_read_from_what_bench_sweep_prints():
    assert bench_against.rates(PRINTED) == {1: 90.47, 2: 148.53}
    assert bench_against.rates("nothing") == {}


@pytest.mark.skipif(not HAS_GIT, reason="needs git and a git checkout")
def test_an_unknown_revision_is_one_line_before_anything_runs(tmp_path):
    (tmp_path / "X.fmu").write_bytes(b"")
    with pytest.raises(ScenarioError, match=r"^git rev-parse --verify: .*"):
        bench_against.against("no-such-revision-xyz", runs=4, pairs=1, fmu_dir=tmp_path)


def test_a_folder_without_fmus_is_refused_before_the_other_checkout_is_built(tmp_path):
    with pytest.raises(ScenarioError, match="no FMUs in .*build_fmus.py"):
        bench_against.against("HEAD", runs=4, pairs=1, fmu_dir=tmp_path)


def test_pairs_must_be_positive(tmp_path):
    with pytest.raises(ScenarioError, match="--pairs 0"):
        bench_against.against("HEAD", runs=4, pairs=0, fmu_dir=tmp_path)


@pytest.mark.slow
@pytest.mark.skipif(not HAS_GIT, reason="needs git and a git checkout")
def test_this_checkout_against_its_own_head(fmu_dir):
    """The committed code against itself: both sides run, the worktree is gone afterwards, and the ratio is
    a ratio of two rates of the same code (within the machine's noise)."""
    before = subprocess.run(["git", "-C", str(REPO), "worktree", "list"], capture_output=True, text=True).stdout
    out = subprocess.run([sys.executable, "-m", "scenarios", "bench", "--sweep", "20", "--against", "HEAD",
                          "--pairs", "1", "--fmus", str(fmu_dir)], cwd=REPO, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr
    assert "against_HEAD_pair_0: 1w old" in out.stdout
    line = [x for x in out.stdout.splitlines() if x.startswith("against_HEAD_20_runs_2_workers")][0]
    ratio = float(line.split("median ratio ")[1].split()[0])
    assert 0.2 < ratio < 5.0
    after = subprocess.run(["git", "-C", str(REPO), "worktree", "list"], capture_output=True, text=True).stdout
    assert after == before


def test_a_checkout_that_lacks_a_package_is_refused(tmp_path):
    """A package missing from the other checkout would be imported from the installed project, and the
    comparison would time this code against itself."""
    (tmp_path / "src" / "scenarios").mkdir(parents=True)
    (tmp_path / "src" / "scenarios" / "__init__.py").write_text("")
    with pytest.raises(ScenarioError, match="does not import its own scenarios and components"):
        bench_against._imports_from(tmp_path / "src", tmp_path)


def test_a_complete_checkout_is_accepted(tmp_path):
    bench_against._imports_from(REPO, tmp_path)
