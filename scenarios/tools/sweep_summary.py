"""A finished study in a few lines: runs, failures, throughput, worker memory, each metric's range, and
``summary.png`` (metric against the first parameter for grids, histograms for samples)."""
from __future__ import annotations

import numpy as np

from .. import files
from .sweep_points import describe
from .sweep_records import SweepResult


def summarize(result: SweepResult, kind: str) -> str:
    ok = [r for r in result.records if r["status"] == "ok"]
    lines = [f"{len(result.records)} runs: {len(ok)} ok, {result.failed} failed, {result.skipped} already done; "
             f"{result.new_runs} new in {result.wall_s:.1f} s = {result.runs_per_s:.2f} runs/s", result.memory_line()]
    bad = [r for r in result.records if r["status"] != "ok"]
    if bad:
        lines.insert(1, f"first failure, {bad[0]['id']} ({describe(bad[0]['settings'])}): {bad[0].get('error', '')} "
                        f"(every failure's reason is in {result.out / 'index.csv'})")
    if not ok:
        return "\n".join(lines)
    mkeys = sorted({k for r in ok for k in r["metrics"]})
    lines.append(f"{'metric':<32} {'min':>12} {'mean':>12} {'max':>12}")
    for k in mkeys:
        v = np.array([r["metrics"].get(k, np.nan) for r in ok], dtype=float)
        if np.all(np.isnan(v)):
            continue
        lines.append(f"{k:<32} {np.nanmin(v):12.4g} {np.nanmean(v):12.4g} {np.nanmax(v):12.4g}")
    plot_summary(result, ok, mkeys, kind)
    return "\n".join(lines)


def plot_summary(result: SweepResult, ok: list[dict], mkeys: list[str], kind: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({k for r in ok for k in r["settings"] if isinstance(r["settings"][k], (int, float))})
    show = [k for k in mkeys if not k.endswith(".max")][:6]
    if not show:
        return
    fig, axes = plt.subplots(len(show), 1, figsize=(7, 2.2 * len(show) + 0.5), squeeze=False)
    for ax, m in zip(axes[:, 0], show):
        v = np.array([r["metrics"].get(m, np.nan) for r in ok], dtype=float)
        if kind == "grid" and keys:
            x = np.array([r["settings"][keys[0]] for r in ok], dtype=float)
            order = np.argsort(x)
            ax.plot(x[order], v[order], "o-", ms=3)
            ax.set_xlabel(keys[0])
            if np.all(x > 0) and x.max() / x.min() > 20:
                ax.set_xscale("log")
        else:
            ax.hist(v[np.isfinite(v)], bins=20)
            ax.set_xlabel(m)
        ax.set_ylabel(m if kind == "grid" else "runs")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    files.write_with(result.out / "summary.png", lambda t: fig.savefig(t, dpi=100, format="png"))
    plt.close(fig)
