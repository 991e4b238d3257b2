"""Parent side: describe the FMUs, run cases in child processes, isolate the case that crashed one.

:func:`run` writes a batch of cases to a file and starts ``driver.py`` on it.  The child prints one JSON
line per finished case.  If it dies (a signal, a non-zero exit, or the hang guard), the first case without a
result is run again on its own: if it dies alone, it gets ``crash`` (exit status or signal, and the tail of
stderr); the cases after it run again in a new batch.  So one crashing case costs a rerun, not the run.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
DRIVER = HERE / "driver.py"
#: hang guard for one child (seconds per case, plus start-up); not a speed check
HANG_PER_CASE, HANG_BASE = 20.0, 60.0

FMUS = ("Cylinder", "GearMotor", "PIDController", "ProportionalValve", "RotationalLoad", "Servovalve",
        "SignalSource", "StateFeedbackController", "TranslationalLoad")

#: parameters every case sets (besides the start values): SignalSource as a ramp, so that y(0), the
#: parameter ``rate`` and the outputs after steps all differ from a default 0
BASE_PARAMS = {"SignalSource": {"kind": 2.0, "initial": 1.5, "rate": 2.0}}
#: a second valid parameter set per FMU (the state-restore and fuzz cases switch between the two)
ALT_PARAMS = {
    "Cylinder": {"piston_mass": 0.9, "viscous_friction": 1500.0},
    "GearMotor": {"rotor_inertia": 0.002},
    "PIDController": {"kp": 0.003, "ki": 0.5},
    "ProportionalValve": {"spool_damping": 9000.0},
    "RotationalLoad": {"damping": 0.01, "inertia": 0.002},
    "Servovalve": {"time_constant": 0.05},
    "SignalSource": {"kind": 2.0, "initial": 0.5, "rate": -3.0},
    "StateFeedbackController": {"omega_c": 80.0},
    "TranslationalLoad": {"stiffness": 3.0e6, "damping": 100.0},
}
#: a parameter value each adapter must refuse at fmi2ExitInitializationMode (only used for SignalSource,
#: the one FMU without inputs; the others get a NaN input before a step)
BAD_PARAM = {"SignalSource": ("kind", 7.0)}


@dataclass
class FMUInfo:
    name: str
    edition: int
    fmu: str          # the .fmu file
    dir: str          # extracted once for the session
    token: str
    vars: dict        # params/inputs/outputs/independent, value references and values
    names: dict       # vr -> variable name
    starts: dict      # vr -> start value (float) of parameters and inputs

    def case(self, cid: str, **kw) -> dict:
        # each case its own instance name, so that the guard's pool never hands one case's instance to another
        c = {"id": cid, "edition": self.edition, "dir": self.dir, "model": self.name, "token": self.token,
             "vars": self.vars, "fmu": self.fmu, "name": f"conf{zlib.crc32(cid.encode()):08x}",
             "state": "instantiated", "ops": []}
        bad = BAD_PARAM.get(self.name)
        if bad:
            c["bad_param"] = [self.vr(bad[0]), bad[1]]
        c.update(kw)
        return c

    def vr(self, name: str) -> int:
        return next(vr for vr, n in self.names.items() if n == name)

    def param_set(self, alt: bool) -> list:
        """[[vr, value]...]: every parameter, start values with the base (and alternative) values on top."""
        values = {vr: v for vr, v in self.vars["params"]}
        for n, v in (ALT_PARAMS[self.name] if alt else {}).items():
            values[self.vr(n)] = v
        return [[vr, v] for vr, v in values.items()]


def describe(fmu: Path, edition: int, workdir: Path) -> FMUInfo:
    """Read the modelDescription, extract the FMU once, and pick the case's parameters and inputs."""
    from tests.fmu.fmu_inputs import INPUTS

    md = read_model_description(str(fmu))
    name = md.coSimulation.modelIdentifier
    folder = workdir / f"{name}_fmi{edition}"
    if not folder.exists():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
    names = {v.valueReference: v.name for v in md.modelVariables}
    starts = {v.valueReference: float(v.start) for v in md.modelVariables
              if v.causality in ("parameter", "input") and v.start is not None}
    base = BASE_PARAMS.get(name, {})
    params = [[v.valueReference, float(base.get(v.name, v.start))] for v in md.modelVariables
              if v.causality == "parameter"]
    inputs = [[v.valueReference, float(INPUTS[name].get(v.name, float(v.start)))] for v in md.modelVariables
              if v.causality == "input"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    indep = next((v.valueReference for v in md.modelVariables if v.causality == "independent"), None)
    return FMUInfo(name, edition, str(fmu), str(folder), md.guid,
                   {"params": params, "inputs": inputs, "outputs": outputs, "independent": indep}, names, starts)


def describe_all(fmu_dir: Path, workdir: Path) -> dict[tuple[int, str], FMUInfo]:
    out = {}
    for edition, sub in ((2, fmu_dir), (3, fmu_dir / "fmi3")):
        for name in FMUS:
            out[(edition, name)] = describe(sub / f"{name}.fmu", edition, workdir)
    return out


def _child(cases: list[dict], env_extra: dict | None = None) -> tuple[list[dict], int | None, str]:
    """Run ``cases`` in one child (``env_extra``: added to its environment): (results in order, exit status
    or None, stderr tail)."""
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as fh:
        json.dump(cases, fh)
        path = fh.name
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env["PYTHONFAULTHANDLER"] = "1"
    env.update(env_extra or {})
    try:
        proc = subprocess.run([sys.executable, str(DRIVER), path], capture_output=True, text=True, env=env,
                              timeout=HANG_BASE + HANG_PER_CASE * len(cases), errors="replace")
        rc, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, out, err = "hang", (exc.stdout or b"").decode(errors="replace") if isinstance(exc.stdout, bytes) \
            else (exc.stdout or ""), "hang guard: no end within the time allowed"
    finally:
        os.unlink(path)
    results = []
    for line in out.splitlines():
        try:
            results.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return results, rc, err[-3000:]


def describe_rc(rc) -> str:
    if rc == "hang":
        return "hang"
    if isinstance(rc, int) and rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name} (exit {rc})"
        except ValueError:
            return f"exit {rc}"
    return f"exit {rc}"


#: child processes at a time (the machine has 2 cores)
WORKERS = 2


def run(cases: list[dict], workers: int = WORKERS, env: dict | None = None) -> dict[str, dict]:
    """Results by case id; a case whose process died has ``crash``; ``exit`` says how a batch whose cases
    all finished ended, if not with status 0 (the same text on each of its cases).  The cases are split into
    ``workers`` contiguous chunks that run side by side; ``env``: added to the children's environment."""
    from concurrent.futures import ThreadPoolExecutor

    if len(cases) < 2 * workers:
        return _run_chunk(cases, env)
    size = -(-len(cases) // workers)
    chunks = [cases[i:i + size] for i in range(0, len(cases), size)]
    results: dict[str, dict] = {}
    with ThreadPoolExecutor(len(chunks)) as pool:
        for part in pool.map(lambda chunk: _run_chunk(chunk, env), chunks):
            results.update(part)
    return results


def _run_chunk(cases: list[dict], env: dict | None = None) -> dict[str, dict]:
    results: dict[str, dict] = {}
    pending = list(cases)
    while pending:
        got, rc, err = _child(pending, env)
        for r in got:
            results[r["id"]] = r
        done = {r["id"] for r in got}
        rest = [c for c in pending if c["id"] not in done]
        if not rest:
            if rc != 0:
                for r in got:
                    r["exit"] = f"{describe_rc(rc)} after all cases ended: {err[-800:]}"
            break
        culprit, rest = rest[0], rest[1:]
        if culprit is not pending[0]:   # others ran before it: does it crash by itself?
            alone, rc1, err1 = _child([culprit], env)
            if alone and rc1 == 0:
                results[culprit["id"]] = dict(alone[0], crash=f"{describe_rc(rc)} in a batch, after other "
                                                              f"cases (alone it passed): {err}")
            else:
                results[culprit["id"]] = {"id": culprit["id"], "crash": f"{describe_rc(rc1)}: {err1}"}
        else:
            results[culprit["id"]] = {"id": culprit["id"], "crash": f"{describe_rc(rc)}: {err}"}
        pending = rest
    return results
