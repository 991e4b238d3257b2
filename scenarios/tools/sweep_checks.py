"""A study checked before any worker starts: its FMUs on this machine, its hooks, and every point.

``run`` would refuse a point for unknown settings or parameters, oversize runs or values that are not numbers;
:func:`check_points` refuses the whole study then, naming the first bad point and its reason.  See
docs/faults.md.
"""
from __future__ import annotations

import math
from pathlib import Path

from ..model import ScenarioError
from .sweep_points import describe


def check_fmu(path: Path) -> None:
    """A one-line ScenarioError naming ``path`` if it is not a readable FMU (a zip with a model description)."""
    import zipfile

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
            if bad is not None:
                raise ScenarioError(f"invalid FMU {path}: {bad} inside it is damaged (CRC); build it again "
                                    "with: python build_fmus.py")
            if "modelDescription.xml" not in z.namelist():
                raise ScenarioError(f"invalid FMU {path}: no modelDescription.xml in it")
        from fmpy import read_model_description
        read_model_description(str(path), validate=False)
    except ScenarioError:
        raise
    except (zipfile.BadZipFile, EOFError) as exc:
        raise ScenarioError(f"invalid FMU {path}: not a complete zip file ({exc}); build it again with: "
                            "python build_fmus.py") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read FMU {path}: {exc.strerror or exc}") from None
    except Exception as exc:             # noqa: BLE001 -- a foreign or damaged model description
        raise ScenarioError(f"invalid FMU {path}: {type(exc).__name__}: {str(exc)[:200]}") from None


def check_fmus(name: str, fmu_dir: Path) -> list[str]:
    """The FMU names scenario ``name`` uses, each one checked on this machine (missing or damaged: one line
    naming the user's file)."""
    from ..catalogue import resolve_scenario

    names = sorted({c.fmu for c in resolve_scenario(name, {}).system.components})
    missing = [n for n in names if not (fmu_dir / f"{n}.fmu").exists()]
    if missing:
        raise ScenarioError(f"missing FMU {fmu_dir / (missing[0] + '.fmu')}; build it with: python build_fmus.py")
    for n in names:
        check_fmu(fmu_dir / f"{n}.fmu")
    return names


def fmu_blobs(name: str, fmu_dir: Path) -> dict[str, bytes]:
    """The bytes of the FMUs scenario ``name`` uses, to ship to the workers (each checked here first)."""
    return {n: (fmu_dir / f"{n}.fmu").read_bytes() for n in check_fmus(name, Path(fmu_dir))}


def check_points(name: str, points: list[dict], fmu_dir: Path) -> None:
    """Refuse the study if any point is one ``run`` would refuse, naming the first bad point and its reason,
    or if a hook of the scenario cannot be imported.

    ``run`` resolves the settings (names, choices, numbers), checks the experiment (finite times, at most
    ``MAX_STEPS`` steps and ``MAX_ROWS`` rows) and sets up the master (every instance parameter and output
    exists in its FMU).  Here the same checks run once per distinct shape of point -- its keys, its text and
    choice values, its experiment values -- and every number is checked to be finite, so a million-point
    sample costs seconds, not a master set-up per point.  Bad physical values (a zero mass) are the FMU's to
    refuse at initialisation: such a run fails and is recorded, as ``run`` would fail it."""
    import copy

    from ..catalogue import EXPERIMENT_KEYS, load_scenario, resolve_scenario
    from ..hooks import check_hooks
    from ..master import Master, check_experiment

    scenario = load_scenario(name)
    check_hooks(scenario)                               # a hook that cannot be imported fails every run
    choice_keys = {k for k, p in scenario.parameters.items() if p.choices}
    timing = set(EXPERIMENT_KEYS)

    def is_timing(k: str, v) -> bool:
        return (k in timing or k.endswith(".step")) and isinstance(v, float)

    def shape(p: dict) -> tuple:
        return tuple(sorted((k, None if (isinstance(v, float) and k not in choice_keys) else str(v))
                            for k, v in p.items()))

    base = None
    bad: list[tuple[int, str]] = []
    checked: dict[tuple, str | None] = {}
    timed: dict[tuple, str | None] = {}
    for i, p in enumerate(points):
        why = next((f"{k} = {v} is not a finite number" for k, v in p.items()
                    if isinstance(v, float) and not math.isfinite(v)), None)
        if why is None:
            key = shape(p)
            if key not in checked:                      # names, choices, text values, the master's set-up
                checked[key] = _check_one(name, p, fmu_dir, resolve_scenario, Master, check_experiment)
            why = checked[key]
        if why is None:
            tkey = tuple(sorted((k, v) for k, v in p.items() if is_timing(k, v)))
            if tkey and tkey not in timed:               # this point's own times and steps
                if base is None:
                    base = resolve_scenario(name, {}).experiment
                e = copy.copy(base)
                e.steps = dict(base.steps)
                for k, v in tkey:
                    if k.endswith(".step"):
                        e.steps[k.split(".", 1)[0]] = v
                    else:
                        setattr(e, k, v)
                try:
                    check_experiment(e)
                    timed[tkey] = None
                except ScenarioError as exc:
                    timed[tkey] = str(exc)
            why = timed.get(tkey) if tkey else None
        if why:
            bad.append((i, why))
    if bad:
        i, why = bad[0]
        raise ScenarioError(f"{len(bad):,} of {len(points):,} points would fail before running; the first, point "
                            f"{i + 1} ({describe(points[i])}): {why}")


def _check_one(name, point, fmu_dir, resolve_scenario, Master, check_experiment) -> str | None:
    from components.parameters import ParameterError

    try:
        resolved = resolve_scenario(name, point)
        check_experiment(resolved.experiment)
        master = Master(resolved.system, resolved.experiment, Path(fmu_dir), resolved.coupling)
        master._finish()
    except (ScenarioError, ParameterError) as exc:
        return str(exc)
    return None
