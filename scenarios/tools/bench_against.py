"""``python -m scenarios bench --sweep RUNS --against REV [--pairs N]``: this checkout's study throughput
against another git revision's, pair by pair.

Issue 23's last target is a rate *relative to older code* ("200 short runs on a 2-worker local cluster, at least
twice the rate of commit 70d43cf, measured in the same session"). On a shared machine the rate moves by a factor
of two within minutes, so one run of each proves nothing. This runs ``bench --sweep RUNS`` of the two checkouts
in turn (old, new, then new, old, ...), each in a fresh process with its own FMU build and its own local
cluster, and prints each pair's ratio and their median.

The other revision is checked out into a temporary git worktree and its FMUs are built there with its own
``build_fmus.py``; its processes run with a temporary directory of their own, so whatever older code leaves
there (the code of 70d43cf left every run's FMU extractions) goes when the comparison ends.
"""
from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from ..model import ScenarioError

#: what ``bench --sweep`` prints per worker count (scenarios.tools.bench.bench_sweep)
_RATE = re.compile(r"^sweep_(\d+)_runs_of_\S+_(\d+)_workers: runs_per_s=([\d.]+)", re.M)


def rates(text: str) -> dict[int, float]:
    """Runs per second by number of workers, from what ``bench --sweep`` printed."""
    return {int(m.group(2)): float(m.group(3)) for m in _RATE.finditer(text)}


def _git(repo: Path, *args: str) -> str:
    try:
        out = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=300)
    except FileNotFoundError:
        raise ScenarioError("--against needs git on the PATH") from None
    except subprocess.TimeoutExpired:
        raise ScenarioError(f"git {' '.join(args[:2])} did not end within 300 s") from None
    if out.returncode != 0:
        why = (out.stderr.strip().splitlines() or ["git failed"])[-1]
        raise ScenarioError(f"git {' '.join(args[:2])}: {why}")
    return out.stdout


def _env(src: Path, tmp: Path) -> dict:
    """A child's environment: ``src``'s packages first, ``tmp`` as its temporary folder."""
    return dict(os.environ, PYTHONPATH=str(src), TMPDIR=str(tmp))


def _sweep(src: Path, fmus: Path, runs: int, tmp: Path, workers: int = 2) -> dict[int, float]:
    env = _env(src, tmp)
    try:
        out = subprocess.run([sys.executable, "-m", "scenarios", "bench", "--sweep", str(runs), "--fmus", str(fmus)],
                             cwd=src, env=env, capture_output=True, text=True, timeout=1800)
    except subprocess.TimeoutExpired:
        raise ScenarioError(f"bench --sweep {runs} of {src} did not end within 1800 s") from None
    found = rates(out.stdout)
    if out.returncode != 0 or workers not in found:
        why = (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]
        raise ScenarioError(f"bench --sweep {runs} of {src} failed: {why[:300]}")
    return found


def _imports_from(src: Path, tmp: Path) -> None:
    """Refuse a checkout whose processes would import the project's packages from anywhere else (a package
    missing from ``src`` would silently come from the installed project)."""
    env = _env(src, tmp)
    out = subprocess.run([sys.executable, "-c", "import scenarios, components; print(scenarios.__file__); "
                          "print(components.__file__)"], cwd=src, env=env, capture_output=True, text=True,
                         timeout=300)
    where = out.stdout.split()
    if out.returncode != 0 or len(where) != 2 or not all(Path(w).resolve().is_relative_to(src.resolve())
                                                          for w in where):
        why = (out.stderr.strip().splitlines() or where or ["nothing"])[-1]
        raise ScenarioError(f"the checkout in {src} does not import its own scenarios and components: {why[:300]}")


def against(rev: str, runs: int = 200, pairs: int = 8, fmu_dir: Path | None = None,
            workers: int = 2) -> list[str]:
    """``pairs`` pairs of ``bench --sweep runs``, this checkout (its FMUs in ``fmu_dir``) against revision
    ``rev``: a line per pair and the median ratio at each number of workers (the target at ``workers``).
    A pair that fails is reported in its line and left out of the medians."""
    from ..run import DEFAULT_FMU_DIR

    if pairs < 1:
        raise ScenarioError(f"--pairs {pairs}: must be at least 1")
    if runs < 2:
        raise ScenarioError(f"--sweep {runs}: a study of at least 2 runs")
    here = Path(__file__).resolve().parents[2]
    fmus_new = Path(fmu_dir or DEFAULT_FMU_DIR).resolve()
    if not any(fmus_new.glob("*.fmu")):
        raise ScenarioError(f"no FMUs in {fmus_new}; build them with: python build_fmus.py")
    commit = _git(here, "rev-parse", "--verify", f"{rev}^{{commit}}").strip()
    lines = []
    ratios: dict[int, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="hydroservo-against-") as tmp:
        tmp = Path(tmp)
        old = tmp / "src"
        scratch = tmp / "tmp"
        scratch.mkdir()
        _git(here, "worktree", "add", "--detach", "--force", str(old), commit)
        try:
            _imports_from(old, scratch)
            env = _env(old, scratch)
            try:
                built = subprocess.run([sys.executable, "build_fmus.py", "--dest", str(tmp / "fmus"), "--quiet"],
                                       cwd=old, env=env, capture_output=True, text=True, timeout=1800)
            except subprocess.TimeoutExpired:
                raise ScenarioError(f"building the FMUs of {rev} did not end within 1800 s") from None
            if built.returncode != 0:
                why = (built.stderr.strip().splitlines() or [f"exit {built.returncode}"])[-1]
                raise ScenarioError(f"building the FMUs of {rev} failed: {why[:300]}")
            for i in range(pairs):
                sides = [("old", old, tmp / "fmus"), ("new", here, fmus_new)]
                got = {}
                try:
                    for label, src, fmus in (sides if i % 2 == 0 else sides[::-1]):
                        got[label] = _sweep(src, fmus, runs, scratch, workers)
                except ScenarioError as exc:
                    lines.append(f"against_{rev}_pair_{i}: failed: {exc}")
                    print(lines[-1], flush=True)
                    continue
                common = sorted(set(got["old"]) & set(got["new"]))
                for n in common:
                    ratios.setdefault(n, []).append(got["new"][n] / got["old"][n])
                pair = " ".join(f"{n}w old {got['old'][n]:.1f} new {got['new'][n]:.1f} runs/s" for n in common)
                lines.append(f"against_{rev}_pair_{i}: {pair} "
                             f"ratio_{workers}w={got['new'][workers] / got['old'][workers]:.2f}")
                print(lines[-1], flush=True)
        finally:
            try:
                _git(here, "worktree", "remove", "--force", str(old))
            except ScenarioError as exc:         # never hides the error that ended the comparison
                print(f"warning: {exc}; remove it with: git worktree prune", file=sys.stderr)
    if not ratios:
        raise ScenarioError(f"every pair failed (the first: {lines[0].split(': ', 1)[1]})")
    for n, values in sorted(ratios.items()):
        verdict = ""
        if n == workers:
            verdict = f" (target >= 2: {'met' if statistics.median(values) >= 2.0 else 'not met'})"
        lines.append(f"against_{rev}_{runs}_runs_{n}_workers: median ratio {statistics.median(values):.2f} "
                     f"over {len(values)} pairs ({min(values):.2f}-{max(values):.2f}){verdict}")
        print(lines[-1], flush=True)
    return lines
