"""Fault injection: `run`, `run-all` and `sweep` killed, interrupted, starved of disk, run twice at once, given
damaged records and fuzzed study definitions -- as a user's machine would.

After every fault: every file parses (or its meta says it is partial), the index (jsonl, csv, parquet) lists
exactly the finished runs, a resumed sweep reruns nothing finished, and the user saw one line.  The default
run holds a fast sample; ``-m slow`` runs every case (kills at seeded random moments, a small tmpfs that fills
up where one can be mounted, the full fuzz).
"""
from __future__ import annotations

import csv
import errno
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed")

from scenarios import files  # noqa: E402
from scenarios.tools.sweep import load_records, run_id, run_point, run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PNG_END = b"IEND\xaeB`\x82"


# --- what must hold after every fault ---------------------------------------------------------------------------
def assert_every_file_whole(out: Path, temporaries_allowed: bool = False) -> None:
    """Every file parses; a CSV of a run whose meta says failed or interrupted is complete as a file too."""
    import pyarrow.parquet as pq

    for f in sorted(out.rglob("*")):
        if f.is_dir() or f.name == ".sweep.lock":
            continue
        if files.is_temp(f):
            assert temporaries_allowed, f"temporary left behind: {f}"
            continue
        data = f.read_bytes()
        if f.suffix == ".json":
            json.loads(data)
        elif f.suffix == ".jsonl":
            assert data == b"" or data.endswith(b"\n"), f"{f} ends mid-line"
            for line in data.decode().splitlines():
                json.loads(line)
        elif f.suffix == ".csv":
            rows = list(csv.reader(data.decode().splitlines()))
            assert rows and all(len(r) == len(rows[0]) for r in rows), f"{f} has a cut row"
        elif f.suffix == ".parquet":
            pq.read_table(f)
        elif f.suffix == ".png":
            assert data.startswith(b"\x89PNG") and data.endswith(PNG_END), f"{f} is cut"


def index_ids(out: Path) -> dict[str, list[str]]:
    import pyarrow.parquet as pq

    got = {}
    if (out / "index.jsonl").exists():
        got["jsonl"] = [json.loads(line)["id"] for line in (out / "index.jsonl").read_text().splitlines()]
    if (out / "index.csv").exists():
        with (out / "index.csv").open() as fh:
            got["csv"] = [r["id"] for r in csv.DictReader(fh)]
    if (out / "index.parquet").exists():
        got["parquet"] = pq.read_table(out / "index.parquet").column("id").to_pylist()
    return got


def assert_index_is_the_finished_runs(out: Path, exact: bool = True) -> set[str]:
    """Each index lists every run once; ``exact``: exactly the finished ones (after a SIGKILL: no more than
    them -- a killed process writes no index at the end, the next sweep rebuilds it)."""
    finished = set(load_records(out, warn=lambda s: None))
    got = index_ids(out)
    for kind, ids in got.items():
        assert len(ids) == len(set(ids)), f"index.{kind} lists a run twice"
        if exact:
            assert set(ids) == finished, f"index.{kind}: {len(set(ids) ^ finished)} runs differ from runs/"
        else:
            assert set(ids) <= finished, f"index.{kind} lists runs that are not in runs/"
    if exact and (finished or got):                  # (a sweep stopped before it began writes nothing)
        assert set(got) == {"jsonl", "csv", "parquet"}, got.keys()
    return finished


def done_stamps(out: Path) -> dict[str, int]:
    return {f.name: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json") if not f.name.endswith(".meta.json")
            and not f.name.endswith(".failed.json")}


def one_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    return lines[0]


def cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "scenarios", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env=env)


def popen(*args, env=None):
    """In a session of its own, so the signal can go to the whole process group as a terminal's Ctrl-C does."""
    return subprocess.Popen([sys.executable, "-m", "scenarios", *map(str, args)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)


def sweep_args(out, fmu_dir, n=80):
    return ["sweep", "velocity_step", "--grid", f"reference=5:60:{n}", "--set", "stop_time=0.02", "--workers", "2",
            "--fmus", fmu_dir, "--out", out, "--quiet"]


def n_done(out: Path) -> int:
    return len(done_stamps(out)) if (out / "runs").exists() else 0


def fault_sweep_then_resume(fmu_dir, out: Path, sig: int, group: bool, after_runs: int, extra_s: float,
                            n: int = 80, client=None) -> dict:
    """Start a sweep, send ``sig`` once ``after_runs`` runs are done plus ``extra_s``, check the folder, resume
    it and check that nothing finished ran again."""
    proc = popen(*sweep_args(out, fmu_dir, n))
    deadline = time.time() + 120
    while time.time() < deadline and n_done(out) < after_runs and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(extra_s)
    if proc.poll() is None:
        (os.killpg if group else os.kill)(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    killed = sig == signal.SIGKILL
    if killed:
        if group:                                    # the workers die with it: nothing may be left running
            time.sleep(0.5)
    elif proc.returncode == 130:
        line = one_line(err)
        assert ("run the same command again to resume" in line            # mid-study
                or "after every run of the study had finished" in line      # in its summary
                or line == "error: interrupted"), line                      # before main() ran
    elif proc.returncode == -sig:
        # the default action ended it: the signal came while the interpreter was still importing, before the
        # command had installed its handlers (it had not started anything), or after the whole study had
        # finished and been written, while the interpreter shut down (a 0.02 s run takes about 9 ms: a signal
        # "after 80 runs" often lands there); at most the one line of a Ctrl-C the command caught first
        assert err.strip() in ("", "error: interrupted"), err
        assert n_done(out) in (0, n), f"{n_done(out)} of {n} runs done when the default action ended the sweep"

    else:
        assert proc.returncode == 0, err             # it finished before the signal
    assert_every_file_whole(out, temporaries_allowed=killed)
    finished = assert_index_is_the_finished_runs(out, exact=not killed)
    index_lines = len(index_ids(out).get("jsonl", []))
    before = done_stamps(out)
    if client is None:
        again = cli(*sweep_args(out, fmu_dir, n))
        assert again.returncode == 0, again.stderr
        assert f"{len(before)} already done" in again.stdout, again.stdout
    else:                                            # the same resume in this process, on a running cluster
        points = [dict(reference=float(x), stop_time=0.02) for x in np.linspace(5, 60, n)]
        res = run_sweep("velocity_step", points, out, fmu_dir=fmu_dir, progress=False, client=client)
        assert res.skipped == len(before) and res.new_runs == n - len(before) and res.failed == 0
    after = done_stamps(out)
    assert all(after[k] == t for k, t in before.items()), "a finished run was written again"
    assert_every_file_whole(out)
    assert len(assert_index_is_the_finished_runs(out)) == n
    return dict(finished=len(finished), jsonl_missing=len(finished) - index_lines, rc=proc.returncode)


# --- fast sample (default run) -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def client():
    import logging

    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_sigterm_to_the_process_group_mid_sweep_then_resume(fmu_dir, tmp_path, client):
    """SIGTERM (a batch scheduler, `timeout`) to the client and its workers: one line, exit 130, the index is the
    finished runs, the resume reruns none of them."""
    # 800 runs, about 3 s on 2 workers at ~250 runs/s (issue 23 made a 0.02 s run about 5 ms): with 160 the study
    # could finish before the signal arrived
    res = fault_sweep_then_resume(fmu_dir, tmp_path / "out", signal.SIGTERM, group=True, after_runs=10,
                                  extra_s=random.Random(20).uniform(0, 0.5), n=800, client=client)
    assert res["rc"] == 130 and res["finished"] >= 10 and res["jsonl_missing"] == 0


def test_ctrl_c_during_run_keeps_the_rows_and_marks_the_meta(fmu_dir, tmp_path):
    """Ctrl-C to `run` (its process group) mid-run: exit 130 and one line, not an FMU failure; CSV, meta and PNG
    of the rows so far, the meta saying "interrupted"."""
    # 200 s of simulated time: several seconds of run even with every FMU step compiled (20 s took under one)
    proc = popen("run", "velocity_step", "--set", "stop_time=200", "--set", "step_size=1e-4", "--fmus", fmu_dir,
                 "--out", tmp_path, "--quiet")
    deadline = time.time() + 60                      # until its FMUs' binaries are loaded (a loaded machine
    while time.time() < deadline and proc.poll() is None:     # can take seconds to import numpy)
        maps = Path(f"/proc/{proc.pid}/maps")
        if maps.exists() and "binaries" in maps.read_text():
            break
        time.sleep(0.05)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    line = one_line(err)
    assert "interrupted (Ctrl-C) at t = " in line and "failed" not in line, line
    meta = json.loads((tmp_path / "velocity_step.meta.json").read_text())
    assert meta["status"] == "interrupted" and meta["error"] is None and 0 <= meta["interrupted_at"] < 200
    assert_every_file_whole(tmp_path)
    rows = (tmp_path / "velocity_step.csv").read_text().splitlines()
    assert meta["interrupted_at"] - 0.01 <= float(rows[-1].split(",")[0]) <= meta["interrupted_at"]


def test_a_keyboard_interrupt_inside_an_fmu_is_an_interrupt(fmu_dir):
    """The Python API without a handler of its own: SIGINT at several moments of a run (inside the FMUs' Python
    or compiled step most of the time) always ends as RunInterrupted with the rows so far, never as a failed FMU
    call.  50 s of simulated time: about a second of run with every FMU step compiled."""
    import threading

    from scenarios import run
    from scenarios.master import RunInterrupted

    outcomes = []
    for i in range(5):
        timer = threading.Timer(0.2 + 0.07 * i, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        try:
            r = run("velocity_step", fmu_dir=fmu_dir, stop_time=50.0)
            outcomes.append(("finished", r.error))
        except RunInterrupted as exc:
            outcomes.append(("interrupted", exc.result.status))
        timer.join()
    assert outcomes == [("interrupted", "interrupted")] * 5, outcomes


def _done_points(fmu_dir, out: Path, n: int = 3) -> list[dict]:
    points = [dict(stop_time=0.01, reference=10.0 + i) for i in range(n)]
    for p in points:
        run_point("velocity_step", p, str(out), str(fmu_dir))
    return points


def test_wrong_shaped_records_are_skipped_with_a_warning_naming_them(fmu_dir, tmp_path, capsys):
    points = _done_points(fmu_dir, tmp_path)
    bad = {"null.json": "null", "list.json": "[]", "half.json": '{"status": "ok"}', "cut.json": '{"id": "ab',
           f"{run_id('velocity_step', points[0])}x.json": '{"id": 3, "status": "ok", "scenario": "s", "settings": {}}'}
    for name, text in bad.items():
        (tmp_path / "runs" / name).write_text(text)
    capsys.readouterr()
    res = run_sweep("velocity_step", points, tmp_path, fmu_dir=fmu_dir, progress=False)   # all done: no cluster
    err = capsys.readouterr().err
    assert res.skipped == 3 and res.new_runs == 0
    for name in bad:
        assert sum(name in line and line.startswith("warning: skipping") for line in err.splitlines()) == 1, err
    assert_index_is_the_finished_runs(tmp_path)
    assert len(index_ids(tmp_path)["csv"]) == 3


def test_a_second_sweep_into_a_busy_folder_is_refused_at_once(fmu_dir, tmp_path):
    from scenarios.tools.sweep import FolderLock

    with FolderLock(tmp_path):
        t0 = time.perf_counter()
        out = cli(*sweep_args(tmp_path, fmu_dir, 4))
        took = time.perf_counter() - t0
    assert out.returncode == 2
    line = one_line(out.stderr)
    assert f"another sweep (pid {os.getpid()}) is writing into {tmp_path}" in line, line
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())
    print(f"busy folder refused in {took:.2f} s")


def test_full_disk_in_a_sweep_reports_the_file_and_keeps_a_consistent_folder(fmu_dir, tmp_path, monkeypatch, client):
    """ENOSPC on the 25th file write of a sweep (injected in the write path): one error naming the file, the
    index write in `finally` neither hides it nor leaves a cut file; the resume completes the study."""
    from scenarios.tools.sweep import SweepWriteError

    writes = []

    def full(path):
        writes.append(path)
        if len(writes) > 25:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    points = [dict(stop_time=0.01, reference=5.0 + i) for i in range(30)]
    monkeypatch.setattr(files, "BEFORE_WRITE", full)
    with pytest.raises(SweepWriteError) as err:
        run_sweep("velocity_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=client)
    monkeypatch.setattr(files, "BEFORE_WRITE", None)
    assert str(writes[25]) in str(err.value) and "No space left on device" in str(err.value)
    assert "\n" not in str(err.value)
    assert_every_file_whole(tmp_path)
    finished = assert_index_is_the_finished_runs(tmp_path, exact=False)     # the index of before the fault
    before = done_stamps(tmp_path)
    assert len(before) == len(finished) > 0
    res = run_sweep("velocity_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=client)
    assert res.skipped == len(before) and res.new_runs == 30 - len(before)
    assert all(done_stamps(tmp_path)[k] == t for k, t in before.items())
    assert len(assert_index_is_the_finished_runs(tmp_path)) == 30


def test_full_disk_during_run_leaves_the_earlier_run_whole(fmu_dir, tmp_path):
    """A `run` into a folder with an earlier run, the disk full at the PNG (the third file): one line naming the
    file, and the earlier CSV, meta and PNG as they were -- never a new CSV beside the old meta and plot."""
    first = cli("run", "force_step", "--set", "stop_time=0.01", "--fmus", fmu_dir, "--out", tmp_path, "--quiet")
    assert first.returncode == 0, first.stderr
    old = {f.name: f.read_bytes() for f in tmp_path.iterdir()}
    env = dict(os.environ, HYDROSERVO_FAULT_ENOSPC_AFTER="2")
    out = cli("run", "force_step", "--set", "stop_time=0.02", "--fmus", fmu_dir, "--out", tmp_path, "--quiet",
              env=env)
    assert out.returncode == 1
    line = one_line(out.stderr)
    assert f"cannot write {tmp_path / 'force_step.png'}: No space left on device" in line, line
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir()} == old
    assert_every_file_whole(tmp_path)


def test_two_studies_in_one_folder_keep_both_in_the_index(fmu_dir, tmp_path):
    a = [dict(stop_time=0.01, reference=5.0 + i) for i in range(3)]
    b = [dict(stop_time=0.01, reference="%.2f" % (30.0 + i)) for i in range(2)]       # text, as --set gives
    for p in a + [dict(x) for x in b]:
        run_point("velocity_step", p, str(tmp_path), str(fmu_dir))
    run_sweep("velocity_step", a, tmp_path, fmu_dir=fmu_dir, progress=False, label="first")
    run_sweep("velocity_step", b, tmp_path, fmu_dir=fmu_dir, progress=False, label="second")
    ids = assert_index_is_the_finished_runs(tmp_path)
    assert ids == {run_id("velocity_step", p) for p in a + b} and len(ids) == 5
    studies = json.loads((tmp_path / "sweep.json").read_text())["studies"]
    assert sorted(s["label"] for s in studies.values()) == ["first", "second"]
    assert all(s["status"] == "complete" for s in studies.values())


def test_run_ids_hash_the_parsed_values():
    ids = {run_id("force_step", {"stop_time": v}) for v in ("0.05", ".05", "0.050", 0.05, " 5e-2")}
    assert len(ids) == 1
    assert run_id("force_step", {"stop_time": "0.05"}) != run_id("force_step", {"stop_time": "0.06"})
    assert run_id("velocity_step", {"controller": "taylor"}) == run_id("velocity_step", {"controller": " taylor"})


def test_broken_fmus_are_named_by_the_users_path(fmu_dir, tmp_path):
    """A cut FMU: sweep and export say which file of the user's, in one line, before any worker starts."""
    broken = tmp_path / "fmus"
    shutil.copytree(fmu_dir, broken)
    data = (broken / "GearMotor.fmu").read_bytes()
    (broken / "GearMotor.fmu").write_bytes(data[: len(data) // 2])
    for args in (sweep_args(tmp_path / "out", broken, 4), ["export", "velocity_step", "--fmus", broken, "--out",
                                                            tmp_path / "ssp"]):
        out = cli(*args)
        assert out.returncode == 2, out.stderr
        line = one_line(out.stderr)
        assert f"invalid FMU {broken / 'GearMotor.fmu'}" in line and "dask-scratch" not in line, line


# --- the fuzz of study definitions ----------------------------------------------------------------------------------
def _fuzz_args(rng: random.Random) -> list[str]:
    keys = ["reference", "load_torque", "stop_time", "servovalve.time_constant", "servovalve.nonexistent",
            "motor.rotor_inertia", "controller", "nope", "step_size", ""]
    nums = ["5", "60", "-1", "0", "1e6", "nan", "inf", "-inf", "1e-9", "x", "", "3", "1000000000", "0.5", ".05"]
    good = {"reference": ["5", "30", "60"], "load_torque": ["0", "1", "5"], "stop_time": ["0.01", "0.02"],
            "servovalve.time_constant": ["0.2", "0.3"], "motor.rotor_inertia": ["0.01", "0.02"],
            "step_size": ["1e-4"]}
    valid = rng.random() < 0.4                     # a definition built to pass, then perhaps one thing spoilt

    def key():
        return rng.choice(sorted(good)) if valid else rng.choice(keys)

    def num(k=None):
        return rng.choice(good[k]) if valid and k in good else rng.choice(nums)

    def dist(k):
        if valid:
            return rng.choice([f"uniform({num(k)},{num(k)})".replace("(60,5)", "(5,60)"), "rel(0.2)",
                               f"normal({num(k)},0.001)"])
        kind = rng.choice(["uniform", "normal", "rel", "choice", "lognormal", ""])
        if kind == "choice":
            return f"choice({'|'.join(rng.choice(['taylor', 'x', '', '1']) for _ in range(rng.randint(0, 3)))})"
        n = rng.choice([0, 1, 2, 3])
        return f"{kind}({','.join(num() for _ in range(n))})"

    args = []
    grid = rng.random() < 0.5
    used = rng.sample(sorted(good), 3) if valid else [key() for _ in range(3)]
    for k in used[:rng.randint(1, 3)]:
        if grid:
            spec = ":".join([num(k), num(k), rng.choice(["1", "2", "3"]) if valid else num()][:rng.choice([2, 3, 3, 3,
                                                                                                        4])])
            if rng.random() < 0.2:
                spec += ":log"
            args += ["--grid", f"{k}={spec}"]
        else:
            args += ["--sample", f"{k}={dist(k)}"]
    for opt, p in (("--runs", 0.8 if not grid else 0.1), ("--seed", 0.3), ("--workers", 0.3), ("--set", 0.2),
                   ("--scheduler", 0.05), ("--max-points", 0.1)):
        if rng.random() < p:
            if opt == "--set":
                args += [opt, f"{key()}={num()}"]
            elif opt == "--scheduler":
                args += [opt, rng.choice(["notaurl", "tcp://", "tcp://host:99999", "::"])]
            elif valid and opt != "--max-points":
                args += [opt, rng.choice(["1", "2", "7"])]
            else:
                args += [opt, rng.choice(["-5", "0", "1", "7", "1000000000", "x", "2.5"])]
    return args


def fuzz(n: int, seed: int, fmu_dir, tmp_path, monkeypatch, capsys) -> dict:
    """``n`` seeded study definitions through the command line's main(); a definition that passes every check
    goes to a stub instead of a cluster.  Each one: exit 0 or 2 and, on 2, one line and no internal error."""
    from scenarios.tools import cli as cli_module
    from scenarios.tools import sweep

    started = []

    def no_cluster(name, todo, out, *args):
        started.append(len(todo))
        # a scheduler address that is well-formed but not there is refused by the real code path
    monkeypatch.setattr(sweep, "_run_todo", no_cluster)
    rng = random.Random(seed)
    codes = {}
    for i in range(n):
        args = ["sweep", "velocity_step", *_fuzz_args(rng), "--fmus", str(fmu_dir), "--out", str(tmp_path / str(i)),
                "--quiet"]
        capsys.readouterr()
        try:
            code = cli_module.main(args)
        except SystemExit as exc:                  # argparse: a non-integer --runs, an option without a value
            code = exc.code
        err = capsys.readouterr().err
        codes[code] = codes.get(code, 0) + 1
        assert code in (0, 2), (args, code, err)
        if code == 2:
            assert "internal error" not in err and "Traceback" not in err, (args, err)
            assert len([line for line in err.strip().splitlines() if line.startswith("error:")]) == 1, (args, err)
    return dict(codes=codes, started=len(started))


def test_fuzzed_study_definitions_end_in_one_line(fmu_dir, tmp_path, monkeypatch, capsys):
    res = fuzz(40, 20, fmu_dir, tmp_path, monkeypatch, capsys)
    assert res["codes"].get(2, 0) > 10 and res["started"] > 5, res


# --- everything (slow) ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_fuzz_of_study_definitions_full(fmu_dir, tmp_path, monkeypatch, capsys):
    res = fuzz(400, 2020, fmu_dir, tmp_path, monkeypatch, capsys)
    print(f"fuzz of 400 study definitions: exit codes {res['codes']}, {res['started']} passed every check")


@pytest.mark.slow
@pytest.mark.parametrize("sig,group", [(signal.SIGKILL, False), (signal.SIGKILL, True), (signal.SIGINT, True),
                                       (signal.SIGINT, False), (signal.SIGTERM, True), (signal.SIGTERM, False)])
def test_sweep_signals_at_random_moments(fmu_dir, tmp_path, sig, group):
    """Each signal at four seeded random moments (from the cluster's start to the study's end) of a sweep of 120
    runs, each followed by a resume; the lines the index lacked after a kill are printed."""
    rng = random.Random(hash((int(sig), group)) & 0xFFFF)
    report = []
    for k in range(4):
        out = tmp_path / f"o{k}"
        res = fault_sweep_then_resume(fmu_dir, out, sig, group, after_runs=rng.choice([0, 10, 40, 80]),
                                      extra_s=rng.uniform(0, 1.0), n=120)
        report.append(res)
    print(f"{signal.Signals(sig).name} {'group' if group else 'client'}: "
          + "; ".join(f"{r['finished']} finished, index.jsonl lacked {r['jsonl_missing']}" for r in report))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_run_and_run_all_signals_at_random_moments(fmu_dir, tmp_path, sig):
    rng = random.Random(int(sig))
    for k in range(3):
        out = tmp_path / f"o{k}"
        cmd = (["run", "velocity_step", "--set", "stop_time=10"] if k < 2 else ["run-all"])
        proc = popen(*cmd, "--fmus", fmu_dir, "--out", out, "--quiet")
        time.sleep(rng.uniform(0.3, 4.0))
        os.killpg(proc.pid, sig)
        _, err = proc.communicate(timeout=120)
        if sig == signal.SIGKILL:
            assert_every_file_whole(out, temporaries_allowed=True)
            continue
        if proc.returncode == 130:
            one_line(err)
        assert_every_file_whole(out)
        for meta in out.glob("*.meta.json"):
            assert json.loads(meta.read_text())["status"] in ("ok", "interrupted")


@pytest.mark.slow
def test_two_sweeps_started_together(fmu_dir, tmp_path):
    """Two identical sweeps into one folder at the same moment: one runs, the other is refused at once with one
    line naming the folder and the pid; every run is computed once."""
    a, b = popen(*sweep_args(tmp_path, fmu_dir, 60)), popen(*sweep_args(tmp_path, fmu_dir, 60))
    results = [(p, *p.communicate(timeout=300)) for p in (a, b)]
    codes = sorted(p.returncode for p, _, _ in results)
    assert codes == [0, 2], [(p.returncode, e) for p, _, e in results]
    refused = next(e for p, _, e in results if p.returncode == 2)
    assert "another sweep (pid " in one_line(refused) and str(tmp_path) in refused
    assert_every_file_whole(tmp_path)
    assert len(assert_index_is_the_finished_runs(tmp_path)) == 60
    pids = {json.loads(f.read_text())["worker_pid"] for f in (tmp_path / "runs").glob("*.json")
            if not f.name.endswith(".meta.json")}
    assert len(pids) <= 2                                  # one cluster did the work


def _can_mount_tmpfs() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k none /mnt"],
                          capture_output=True).returncode == 0


@pytest.mark.slow
def test_a_real_full_disk_in_a_small_tmpfs(fmu_dir, tmp_path):
    """A sweep into a 400 kB tmpfs (a mount namespace of its own), then the checks inside the same namespace:
    the disk fills up part-way; one line naming the file; every file whole; the index the finished runs."""
    if not _can_mount_tmpfs():
        pytest.skip("needs unshare -m and mount (root or CAP_SYS_ADMIN) for a small tmpfs")
    out = tmp_path / "small"
    out.mkdir()
    checker = tmp_path / "check.py"
    checker.write_text(f"""
import sys
sys.path.insert(0, {str(ROOT)!r}); sys.path.insert(0, {str(Path(__file__).parent)!r})
from pathlib import Path
import faults_test as ft
out = Path({str(out)!r})
ft.assert_every_file_whole(out)
print(len(ft.assert_index_is_the_finished_runs(out, exact=False)))
""")
    sweep = " ".join(f"'{a}'" for a in [sys.executable, "-m", "scenarios", *map(str, sweep_args(out, fmu_dir, 120))])
    script = (f"mount -t tmpfs -o size=400k none {out} && cd {ROOT} && {sweep} 2>{tmp_path}/err; "
              f"echo rc=$?; {sys.executable} {checker}")
    res = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    err = (tmp_path / "err").read_text()
    assert "rc=1" in res.stdout, (res.stdout, res.stderr, err)
    line = one_line(err)
    assert "No space left on device" in line and f"cannot write {out}" in line, line
    assert res.stdout.strip().splitlines()[-1].isdigit(), res.stderr


def test_writers_of_one_file_never_share_a_temporary(tmp_path):
    """Two processes writing the same result file 1,000 times each (two sweeps' index.csv.tmp collided: 486 of
    6,000 writes failed): every write succeeds and the file is always one writer's whole text."""
    code = ("import importlib.util, sys; from pathlib import Path\n"       # files.py alone: no numpy to import
            f"spec = importlib.util.spec_from_file_location('f', {str(ROOT / 'scenarios' / 'files.py')!r})\n"
            "files = importlib.util.module_from_spec(spec); spec.loader.exec_module(files)\n"
            "for i in range(1000): files.write_text(Path(sys.argv[1]), (sys.argv[2] + '\\n') * 500, sync=False)\n")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "index.csv"), tag], cwd=ROOT,
                              stderr=subprocess.PIPE, text=True) for tag in ("a,b", "c,d")]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    assert (tmp_path / "index.csv").read_text() in {("a,b\n") * 500, ("c,d\n") * 500}
    assert list(tmp_path.iterdir()) == [tmp_path / "index.csv"]
