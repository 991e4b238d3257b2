"""Command line: ``python -m scenarios {list,run,run-all,reproduce,calibrate,export,sweep,bench} ...``.

Every error a user can make (unknown scenario, component, variable or
parameter, malformed value, missing or invalid FMU) ends with exit status 2
and one line naming what is wrong and the valid choices; an FMU that fails
mid-run ends with status 1 after the CSV with every row up to the failure has
been written; a result that cannot be written (a full disk) ends with status 1
and one line naming the file; Ctrl-C or SIGTERM ends with status 130 after
what was computed is written (see docs/faults.md).
"""
from __future__ import annotations

import argparse
import signal
import sys
import zipfile
from pathlib import Path

from components.parameters import ParameterError

from .. import files
from ..catalogue import load_scenario, scenario_names, settable
from ..master import RunInterrupted
from ..model import ScenarioError
from ..run import DEFAULT_FMU_DIR, run_to_files
from .sweep import SweepWriteError


class OutputError(Exception):
    """A result could not be written; exit status 1."""


def _parse_sets(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ScenarioError(f"--set {item!r}: expected key=value")
        key, value = item.split("=", 1)
        out[key.strip()] = value.strip()
    return out


def cmd_list(args) -> int:
    for name in scenario_names():
        sc = load_scenario(name)
        print(f"{name}: {sc.description}")
        for key, default, unit, desc in settable(sc):
            unit_txt = f" [{unit}]" if unit else ""
            print(f"    {key} = {default}{unit_txt}  {desc}")
    return 0


def _with_outputs(overrides: dict, args) -> dict:
    """``--output`` (repeatable, ``all``) as the ``outputs`` setting."""
    if getattr(args, "output", None):
        return dict(overrides, outputs=",".join(args.output))
    return overrides


def _interrupted(stop, exc: RunInterrupted, csv_path: Path, extra: str = "") -> files.Interrupted:
    return files.Interrupted(f"interrupted ({stop.name}) at t = {exc.result.failed_at:.6g} s; the rows up to then "
                             f"are in {csv_path} (meta status: interrupted){extra}")


def _write_failed(exc: OSError, out: Path) -> OutputError:
    return OutputError(f"cannot write {exc.filename}: {exc.strerror or exc}; nothing in {out} was replaced "
                       "(an earlier run's files there are as they were)")


def cmd_run(args) -> int:
    overrides = _with_outputs(_parse_sets(args.set), args)
    out = _writable(args.out)
    name = Path(args.name).stem if args.name.endswith(".toml") else args.name     # the files' stem
    with files.StopFlag() as stop:
        try:
            result = run_to_files(args.name, out, overrides, Path(args.fmus), show_progress=not args.quiet,
                                  stop=stop, one_ode=args.one_ode)
        except RunInterrupted as exc:
            raise _interrupted(stop, exc, out / (name + ".csv")) from None
        except files.WriteError as exc:
            raise _write_failed(exc, out) from None
    if result.error:
        print(f"error: {result.error} (rows up to the failure in {out / (name + '.csv')})", file=sys.stderr)
        return 1
    if not args.quiet:
        how = (f"one ODE, {result.meta['rhs_evaluations']} right-hand-side evaluations" if args.one_ode
               else f"{result.steps} steps")
        print(f"wrote {out / (name + '.csv')} and {out / (name + '.png')} "
              f"({how}, {result.wall_time:.2f} s wall)")
    return 0


def cmd_run_all(args) -> int:
    out = _writable(args.out)
    failed = []
    names = scenario_names()
    with files.StopFlag() as stop:
        for i, name in enumerate(names):
            try:
                result = run_to_files(name, out, {}, Path(args.fmus), show_progress=not args.quiet, stop=stop)
            except RunInterrupted as exc:
                raise _interrupted(stop, exc, out / (name + ".csv"), f"; {i} of {len(names)} scenarios finished "
                                   "before it") from None
            except files.WriteError as exc:
                raise _write_failed(exc, out) from None
            _report(name, result, failed)
            if stop.pressed:
                raise files.Interrupted(f"interrupted ({stop.name}) after {i + 1} of {len(names)} scenarios; "
                                        f"their files are in {out}")
    print(f"wrote {len(names)} scenarios to {out}/ (NAME.csv, NAME.meta.json, NAME.png)")
    return 1 if failed else 0


def _report(name, result, failed) -> None:
    status = "ok" if result.ok else f"FAILED: {result.error}"
    print(f"{name}: {result.steps} steps, {result.wall_time:.2f} s wall, {status}")
    if not result.ok:
        failed.append(name)


PAPERS = ("cho2001", "kim1992")


def _writable(folder: str | Path) -> Path:
    """The output folder, created and probed before any run: an unwritable ``--out`` is a one-line error
    at once, not a traceback after the work is done."""
    import tempfile

    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe_"):
            pass
    except OSError as exc:
        raise ScenarioError(f"--out {path} is not writable: {exc.strerror or exc}") from None
    return path


def cmd_reproduce(args) -> int:
    if args.paper not in PAPERS:
        raise ScenarioError(f"unknown paper {args.paper!r}; valid: {', '.join(PAPERS)}")
    out = _writable(args.out)
    if args.paper == "kim1992":
        from ..papers.reproduce_kim import reproduce

        reproduce(out, Path(args.fmus), show_progress=not args.quiet, loaded_start=args.loaded_start)
    else:
        if args.loaded_start != "equilibrium":
            raise ScenarioError("--loaded-start applies to kim1992 only")
        from ..papers.reproduce_cho import reproduce

        reproduce(out, Path(args.fmus), show_progress=not args.quiet)
    print(f"wrote {out}/ (figures, csv/, metrics.json, report.md)")
    return 0


def cmd_calibrate(args) -> int:
    if args.paper != "cho2001":
        raise ScenarioError(f"only cho2001 has unknown parameters to calibrate; got {args.paper!r}")
    from ..papers.calibrate_cho import TARGETS, UNKNOWNS, calibrate, explain, write_defaults

    if args.targets not in TARGETS:
        raise ScenarioError(f"unknown target set {args.targets!r}; valid: {', '.join(TARGETS)}")
    cal = calibrate(args.targets)
    for name, value in cal.values.items():
        section, lo, hi = UNKNOWNS[name]
        print(f"{section}.{name} = {value:.5g}   (bounds {lo:g} .. {hi:g})")
    for line in explain(cal):
        print(line)
    if args.write:
        write_defaults(cal)
        print("wrote components/params/cho2001.toml; rebuild the FMUs: python build_fmus.py")
    return 0


def cmd_export(args) -> int:
    from .interop import export_ssp
    from .sweep import check_fmus

    overrides = _with_outputs(_parse_sets(args.set), args)
    from ..catalogue import resolve_scenario
    resolve_scenario(args.name, overrides)           # an unknown scenario or setting first, as for run
    check_fmus(args.name, Path(args.fmus))           # a missing or damaged FMU: one line naming it
    if args.container:
        from .container import export_container
        path = export_container(args.name, _writable(args.out), overrides, Path(args.fmus))
    else:
        path = export_ssp(args.name, _writable(args.out), overrides, Path(args.fmus))
    print(f"wrote {path}")
    return 0


def cmd_sweep(args) -> int:
    from .sweep import (check_runs, check_scheduler, check_seed, check_workers, default_of, parse_grid,
                        parse_samples, run_sweep, summarize)

    # every option first: a bad study is refused before the output folder, the FMUs or a cluster are touched
    if args.max_points < 1:
        raise ScenarioError(f"--max-points {args.max_points}: must be >= 1")
    if args.workers is not None:
        check_workers(args.workers)
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
        if args.workers is not None:
            raise ScenarioError("use --workers (a local cluster) or --scheduler (an existing one), not both")
    check_seed(args.seed)
    if args.runs is not None:
        check_runs(args.runs, args.max_points)
    common = dict(workers=args.workers, scheduler=args.scheduler, fmu_dir=Path(args.fmus),
                  progress=not args.quiet)
    if args.study:
        from ..papers.studies import STUDIES
        if args.study not in STUDIES:
            raise ScenarioError(f"unknown study {args.study!r}; valid: {', '.join(STUDIES)}")
        if args.name or args.grid or args.sample or args.set or args.output:
            raise ScenarioError(f"--study {args.study} takes no scenario, --grid, --sample, --set or --output")
        if args.runs is not None and args.study != "kim_robustness":
            raise ScenarioError("--runs applies to --study kim_robustness only")
        fn = STUDIES[args.study]
        extra = {"runs": args.runs} if args.runs is not None else {}
        out = _writable(args.out)
        with files.StopFlag() as stop:           # the study's own analysis after the sweep: stopped at its end
            text = fn(out, **extra, **common)
        _finished_anyway(stop, out)
        print(text)
        return 0
    if not args.name:
        raise ScenarioError("sweep needs a scenario name or --study")
    load_scenario(args.name)
    base = _with_outputs(_parse_sets(args.set), args)
    if args.grid and args.sample:
        raise ScenarioError("use --grid or --sample, not both")
    if args.grid:
        if args.runs is not None:
            raise ScenarioError("--runs applies to --sample only (a grid has its counts)")
        twice = sorted(set(base) & {g.partition("=")[0].strip() for g in args.grid})
        if twice:
            raise ScenarioError(f"{twice[0]} is given by --set and --grid; give it once")
        points, kind = parse_grid(args.grid, args.max_points), "grid"
    elif args.sample:
        if args.runs is None:
            raise ScenarioError("--sample needs --runs N")
        twice = sorted(set(base) & {g.partition("=")[0].strip() for g in args.sample})
        if twice:
            raise ScenarioError(f"{twice[0]} is given by --set and --sample; give it once")
        points, kind = parse_samples(args.sample, args.runs, lambda k: default_of(args.name, k), args.seed,
                                     args.max_points), "sample"
    else:
        raise ScenarioError("sweep needs --grid or --sample")
    points = [dict(base, **p) for p in points]
    out = _writable(args.out)
    with files.StopFlag() as stop:               # a signal after the runs (index, summary, plots): at the end
        result = run_sweep(args.name, points, out, max_points=args.max_points, **common)
        text = summarize(result, kind)
    _finished_anyway(stop, out)
    print(text)
    return 1 if result.failed else 0


def _finished_anyway(stop, out: Path) -> None:
    if stop.pressed:
        raise files.Interrupted(f"interrupted ({stop.name}) after every run of the study had finished; they are all "
                                f"in {out}, and the same command again only writes the summary")


def cmd_bench(args) -> int:
    from .bench import BENCHMARKS, main

    names = args.names or None
    for n in names or []:
        if n not in BENCHMARKS:
            raise ScenarioError(f"no benchmark {n!r}; valid: {', '.join(BENCHMARKS)}")
    # an option the chosen mode does not use is refused, not ignored
    mode = "--against" if args.against else "--sweep" if args.sweep else "--rhs" if args.rhs else None
    if args.pairs is not None and not args.against:
        raise ScenarioError(f"--pairs {args.pairs} applies to --against only (pairs of runs of two revisions)")
    if mode is not None and (names or args.repeat is not None):
        given = " ".join(names or []) if names else f"--repeat {args.repeat}"
        raise ScenarioError(f"{given}: not used with {mode}, which runs its own measurement "
                            "(benchmark names and --repeat are for the default bench)")
    if args.against:
        from .bench_against import against
        against(args.against, 200 if args.sweep is None else args.sweep, 8 if args.pairs is None else args.pairs,
                Path(args.fmus))
        return 0
    if args.sweep:
        from .bench import bench_sweep
        bench_sweep(args.sweep, Path(args.fmus))
        return 0
    if args.rhs:
        from .bench import rhs_rates
        rhs_rates()
        return 0
    main(names, Path(args.fmus), 3 if args.repeat is None else args.repeat)
    return 0


def _io(parser: argparse.ArgumentParser, out: str = "out", quiet: bool = True) -> None:
    """The options every producing command shares: --out, --fmus and (usually) --quiet."""
    parser.add_argument("--out", default=out, help=f"output folder (default: {out})")
    parser.add_argument("--fmus", default=str(DEFAULT_FMU_DIR), help="folder with the built FMUs (default: fmus/)")
    if quiet:
        parser.add_argument("--quiet", action="store_true", help="no progress bar or summary")


class _Parser(argparse.ArgumentParser):
    """argparse's errors as one line, like every other error of the command line (exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"error: {message} (see: {self.prog} --help)\n")


def _prog() -> str:
    """The name the user typed: ``hydroservo`` (the installed command) or ``python -m scenarios``."""
    import os

    return "hydroservo" if os.path.basename(sys.argv[0] or "") == "hydroservo" else "python -m scenarios"


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=_prog(), description="Co-simulate the HydroServo FMU scenarios with FMPy.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    pl = sub.add_parser("list", help="every scenario with its settable parameters",
                        description="List every scenario with a one-line description and its settable "
                                    "parameters (units, defaults).")
    pl.set_defaults(func=cmd_list)
    pr = sub.add_parser("run", help="run one scenario, write NAME.csv and NAME.png",
                        description="Run a scenario; write DIR/NAME.csv (time first, SI units; units in "
                                    "NAME.meta.json) and DIR/NAME.png.")
    pr.add_argument("name", help="scenario name (see: hydroservo list) or the path of an experiment file NAME.toml")
    pr.add_argument("--output", action="append", metavar="INSTANCE.VARIABLE",
                    help="also record this variable (repeatable; 'all': every output and driven input)")
    pr.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="named parameter, stop_time, step_size, coupling, instance.step or instance.parameter")
    pr.add_argument("--one-ode", action="store_true",
                    help="integrate the circuit as one ODE (the FMUs' continuous forms, Radau) instead of "
                         "co-simulating it: the same CSV columns, no FMU loaded")
    _io(pr)
    pr.set_defaults(func=cmd_run)
    pa = sub.add_parser("run-all", help="run every scenario with its defaults",
                        description="Run every scenario with its defaults; write DIR/NAME.csv and DIR/NAME.png each.")
    _io(pa)
    pa.set_defaults(func=cmd_run_all)
    pp = sub.add_parser("reproduce", help="reproduce a paper: figures, CSVs, metrics.json, report.md",
                        description="Reproduce cho2001 or kim1992 with the FMU co-simulation: every figure as PNG "
                                    "(paper figure number in the name), the CSVs, metrics.json and report.md.")
    pp.add_argument("paper", help="cho2001 | kim1992")
    pp.add_argument("--loaded-start", choices=("equilibrium", "zero"), default="equilibrium",
                    help="kim1992: runs loaded from t = 0 start at standstill with the load held (default) or "
                         "from the zero state")
    _io(pp)
    pp.set_defaults(func=cmd_reproduce)
    pc = sub.add_parser("calibrate", help="fit the thesis's unknown parameters (cho2001)",
                        description="Fit P_s, C_d, b_s, b_p and K_A*K_sol of Cho (2001) to the thesis's step and "
                                    "breakaway numbers (scipy.optimize on the linear model).")
    pc.add_argument("paper", help="cho2001")
    pc.add_argument("--targets", default="simulated", help="simulated (default) | experiment")
    pc.add_argument("--write", action="store_true", help="make the result the default parameter file")
    pc.set_defaults(func=cmd_calibrate)
    pe = sub.add_parser("export", help="write a self-contained .ssp (or one container FMU) of a scenario",
                        description="Write DIR/NAME.ssp: the FMUs, SystemStructure.ssd with connections and parameter "
                                    "bindings (overrides applied) and a SignalSource FMU per input signal. With "
                                    "--container: DIR/NAME.fmu, one FMU holding the whole scenario.")
    pe.add_argument("name", help="scenario name")
    pe.add_argument("--output", action="append", metavar="INSTANCE.VARIABLE",
                    help="also record this variable (repeatable; 'all': every output and driven input)")
    pe.add_argument("--set", action="append", metavar="KEY=VALUE", help="as for run")
    _io(pe, quiet=False)
    pe.add_argument("--container", action="store_true", help="one container FMU instead of an .ssp")
    pe.set_defaults(func=cmd_export)
    ps = sub.add_parser("sweep", help="parameter grid or Monte Carlo of a scenario on Dask",
                        description="Run a grid (--grid key=start:stop:count[:log]) or a sample (--sample "
                                    "key=uniform(a,b)|normal(mu,sigma)|rel(f)|choice(a|b) with --runs N) of a scenario "
                                    "on a local Dask cluster (--workers, default one per core) or an existing one "
                                    "(--scheduler ADDRESS). Every run is written as it completes; re-running skips "
                                    "finished runs. --study cho_kp | kim_robustness runs a shipped design study.")
    ps.add_argument("name", nargs="?", help="scenario name")
    ps.add_argument("--output", action="append", metavar="INSTANCE.VARIABLE",
                    help="also record this variable (repeatable; 'all': every output and driven input)")
    ps.add_argument("--grid", action="append", metavar="KEY=START:STOP:COUNT[:log]")
    ps.add_argument("--sample", action="append", metavar="KEY=DIST")
    ps.add_argument("--runs", type=int, help="number of samples (per controller for kim_robustness)")
    ps.add_argument("--seed", type=int, default=1, help="random seed of --sample (default 1)")
    ps.add_argument("--set", action="append", metavar="KEY=VALUE", help="fixed settings for every run")
    ps.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    ps.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    ps.add_argument("--study", help="cho_kp | kim_robustness")
    ps.add_argument("--max-points", type=int, default=1_000_000,
                    help="refuse a study of more points than this (default 1,000,000)")
    _io(ps, out="out/sweep")
    ps.set_defaults(func=cmd_sweep)
    pb = sub.add_parser("bench", help="co-simulation cost against a monolithic RK4 baseline",
                        description="Print NAME: cosim_s=... monolithic_s=... ratio=... rtf=... per benchmark.")
    pb.add_argument("names", nargs="*", help="benchmarks (default: all)")
    pb.add_argument("--repeat", type=int, default=None, help="best of N runs (default 3)")
    pb.add_argument("--sweep", type=int, metavar="RUNS", help="instead: sweep throughput on 1 and 2 workers")
    pb.add_argument("--against", metavar="REV",
                    help="with --sweep (default 200 runs): this checkout against git revision REV, in turn, "
                         "each with its own FMU build; the ratio pair by pair and its median")
    pb.add_argument("--pairs", type=int, default=None, help="pairs of runs for --against (default 8)")
    pb.add_argument("--rhs", action="store_true",
                    help="instead: right-hand-side calls/s of the one-ODE model against the hand-coupled references")
    pb.add_argument("--fmus", default=str(DEFAULT_FMU_DIR), help="folder with the built FMUs")
    pb.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        # python -m scenarios loads with SIGINT blocked (scenarios/__init__.py): a Ctrl-C meanwhile lands here
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        args = parser.parse_args(argv)
        return args.func(args)
    except (ScenarioError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except files.Interrupted as exc:   # Ctrl-C or SIGTERM: what finished is kept (a sweep: the same command resumes)
        print(f"error: {exc}", file=sys.stderr)
        return 130
    except (OutputError, SweepWriteError) as exc:     # a full disk while writing results
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except files.WriteError as exc:
        print(f"error: cannot write {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:   # e.g. piped into head
        return 0
    except OSError as exc:    # an unwritable --out, a full disk, a missing file
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        print(f"error: cannot access{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except zipfile.BadZipFile as exc:   # an FMU that is not a zip file, found past the checks
        print(f"error: invalid FMU (not a zip file): {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # never a traceback: one line, and what to report
        print(f"error: internal error {type(exc).__name__}: {exc} (please report this with the command line)",
              file=sys.stderr)
        return 2
