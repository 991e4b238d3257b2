"""The points of a study: ``--grid`` products, ``--sample`` draws, and the defaults ``rel()`` varies.

Each is refused with a one-line :class:`~scenarios.model.ScenarioError` before anything is allocated: more than
:data:`MAX_POINTS` points (from the axis lengths or ``--runs``), bad distributions, a key given twice.
Distributions for ``--sample``: ``uniform(a,b)``, ``normal(mu,sigma)``, ``rel(f)`` (uniform within +-f of the
scenario's default value of that key), ``choice(a|b|c)``.
"""
from __future__ import annotations

import math
import re
from typing import Callable

import numpy as np

from ..model import ScenarioError


#: most points one study may have (checked from the axis lengths or --runs, before anything is allocated);
#: at 100 runs/s this is some three hours on two cores
MAX_POINTS = 1_000_000


def too_many(n: int, what: str, limit: int) -> ScenarioError:
    return ScenarioError(f"{what} gives {n:,} points, more than the limit of {limit:,} points per study "
                         f"(--max-points); split the study or use fewer points")


def parse_grid(items: list[str], max_points: int = MAX_POINTS) -> list[dict[str, float]]:
    """Points of the product of ``key=start:stop:count[:log]`` axes, refused above ``max_points`` (from the
    axis lengths, before any point is made)."""
    specs = []
    seen = set()
    for item in items:
        key, _, spec = item.partition("=")
        key = key.strip()
        parts = spec.split(":")
        if not key or len(parts) not in (3, 4):
            raise ScenarioError(f"--grid {item!r}: expected key=start:stop:count[:log]")
        if key in seen:
            raise ScenarioError(f"--grid {item!r}: {key} is given twice; give each key once")
        seen.add(key)
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ScenarioError(f"--grid {item!r}: start, stop must be numbers and count an integer") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ScenarioError(f"--grid {item!r}: start and stop must be finite numbers")
        if n < 1:
            raise ScenarioError(f"--grid {item!r}: count must be >= 1")
        if n > max_points:
            raise too_many(n, f"--grid {item!r}", max_points)
        if len(parts) == 4 and (parts[3] != "log" or a <= 0 or b <= 0):
            raise ScenarioError(f"--grid {item!r}: ':log' needs positive start and stop")
        specs.append((key, a, b, n, len(parts) == 4))
    total = math.prod(n for *_, n, _ in specs)
    if total > max_points:
        raise too_many(total, "the grid (" + " x ".join(str(n) for *_, n, _ in specs) + ")", max_points)
    axes = [(key, [float(v) for v in (np.geomspace(a, b, n) if log else np.linspace(a, b, n))])
            for key, a, b, n, log in specs]
    points = [{}]
    for key, values in axes:
        points = [dict(p, **{key: v}) for p in points for v in values]
    return points


_DIST = re.compile(r"^(uniform|normal|rel|choice)\((.*)\)$")


def check_runs(runs, max_points: int = MAX_POINTS, what: str = "--runs") -> int:
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ScenarioError(f"{what} {runs!r}: must be a whole number >= 1")
    if runs > max_points:
        raise too_many(int(runs), f"{what} {runs}", max_points)
    return int(runs)


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 63:
        raise ScenarioError(f"--seed {seed!r}: must be a whole number from 0 to 2**63 - 1")
    return int(seed)


def parse_samples(items: list[str], runs: int, defaults: Callable[[str], float], seed: int = 1,
                  max_points: int = MAX_POINTS) -> list[dict]:
    """``runs`` points drawn from ``key=dist`` items; a bad distribution is a one-line ScenarioError."""
    runs = check_runs(runs, max_points)
    rng = np.random.default_rng(check_seed(seed))
    draws: dict[str, list] = {}
    for item in items:
        key, _, spec = item.partition("=")
        key = key.strip()
        m = _DIST.match(spec.strip())
        if not key or not m:
            raise ScenarioError(f"--sample {item!r}: expected key=uniform(a,b) | normal(mu,sigma) | rel(f) | "
                                "choice(a|b|...)")
        if key in draws:
            raise ScenarioError(f"--sample {item!r}: {key} is given twice; give each key once")
        kind, args = m.group(1), m.group(2)
        if kind == "choice":
            options = [a.strip() for a in args.split("|") if a.strip()]
            if not options:
                raise ScenarioError(f"--sample {item!r}: choice needs at least one option, e.g. choice(a|b)")
            draws[key] = [options[i] for i in rng.integers(0, len(options), runs)]
            continue
        try:
            nums = [float(a) for a in args.split(",")]
        except ValueError:
            raise ScenarioError(f"--sample {item!r}: arguments must be numbers") from None
        if not all(math.isfinite(x) for x in nums):
            raise ScenarioError(f"--sample {item!r}: arguments must be finite numbers")
        if kind == "uniform" and len(nums) == 2:
            if nums[0] > nums[1]:
                raise ScenarioError(f"--sample {item!r}: uniform(a,b) needs a <= b")
            draws[key] = list(rng.uniform(nums[0], nums[1], runs))
        elif kind == "normal" and len(nums) == 2:
            if nums[1] < 0:
                raise ScenarioError(f"--sample {item!r}: normal(mu,sigma) needs sigma >= 0")
            draws[key] = list(rng.normal(nums[0], nums[1], runs))
        elif kind == "rel" and len(nums) == 1:
            if not 0 <= nums[0] < 1:
                raise ScenarioError(f"--sample {item!r}: rel(f) needs 0 <= f < 1 (a fraction of the default)")
            base = defaults(key)
            if not (isinstance(base, (int, float)) and math.isfinite(base)):
                raise ScenarioError(f"--sample {item!r}: the default of {key} is {base!r}, not a number to vary")
            draws[key] = list(base * (1 + rng.uniform(-nums[0], nums[0], runs)))
        else:
            raise ScenarioError(f"--sample {item!r}: wrong number of arguments for {kind}")
    return [{k: (float(v[i]) if not isinstance(v[i], str) else v[i]) for k, v in draws.items()} for i in range(runs)]


def default_of(name: str, key: str) -> float:
    """The default value of a sweep key (named parameter or instance.parameter) of a scenario."""
    from ..catalogue import load_scenario
    from ..reference import component_parameters
    from ..catalogue import resolve_scenario

    sc = load_scenario(name)
    if key in sc.parameters:
        return sc.parameters[key].default
    if "." in key:
        inst, var = key.split(".", 1)
        resolved = resolve_scenario(name, {})
        names = [c.name for c in resolved.system.components]
        if inst not in names:
            raise ScenarioError(f"rel() of {key!r}: unknown component {inst!r}; valid: {', '.join(names)}")
        try:
            params = component_parameters(resolved, inst)
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise ScenarioError(f"rel() of {key!r}: {inst} has no parameter defaults ({exc})") from None
        try:
            value = params[var]
        except (KeyError, TypeError, AttributeError):
            value = getattr(params, var, None)
        if value is None:
            raise ScenarioError(f"rel() of {key!r}: {inst} has no parameter {var!r}")
        return float(value)
    raise ScenarioError(f"rel() needs a default for {key!r}")


def describe(point: dict, limit: int = 4) -> str:
    items = [f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in point.items()]
    return ", ".join(items[:limit]) + (", ..." if len(items) > limit else "")
