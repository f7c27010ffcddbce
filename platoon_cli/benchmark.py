"""``platoon benchmark``: policies x conditions x held-out seeds, with honest statistics.

Where does a learned policy beat the paper's spline + PI controller, and where does it not? A
suite (``--suite quick|full``: ``training/suites/quick.toml``, ``training/suites/full.toml``) or any
experiment file (``--config FILE``) names the conditions (message loss, latency, outages, laser
faults, slip, people, all combined; with ground truth and with SLAM; platoon sizes) and the
policies (``paper``, ``pure_pursuit``, ``random``, the shipped learned policies); ``--policy``
adds one to every condition (a shipped policy's name, ``PATH.zip``, a run folder, or
``module:attr``), ``--runs DIR`` gives the models of the experiment's ``learned`` policy (the
``--out`` of ``platoon train --config FILE``). Learned policies run behind the speed governor's
safety shield unless ``--no-shield``; the report says per policy whether it was on.

Output in ``--out``: ``results.json`` (marl-eval's format), ``statistics.json``, ``results.md``
(tables with 95 % confidence intervals, the probability of improvement over the paper's
controller, and beside each table the command that reproduces it), ``plots/`` (performance
profiles, per-condition bars with intervals, error vs fault level), ``experiment.toml`` (the
resolved suite) and ``cells/`` (one file per condition and policy).

**Resumable per cell.** A cell already in ``--out`` (same env, seeds and policy: its key) is not
played again; an interrupted benchmark continues with the same command. A cell of another setup
is refused (``--overwrite`` recomputes it). **Ctrl-C** lets the running cells finish and keeps
every finished one (a second Ctrl-C stops at once), exit status 130. Cells run in ``--jobs`` worker
processes, or as Ray tasks with ``--ray ADDRESS`` (``local`` starts a local Ray; ``auto`` joins the
cluster of this node). Every option, policy and the output folder are checked before the first
episode (bad input: one line, exit status 2, nothing written).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from platoon_cli.support import EXIT_STATUS_HELP, CliError, GracefulInterrupt, Interrupted, int_arg, requires

__all__ = ["add_benchmark_arguments", "run_from_args", "run_plan", "register_cli", "PROG"]

PROG = "platoon benchmark"
NOTICE = "finishing the running cells, keeping every finished one (Ctrl-C again to stop at once)"


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The options of a benchmark run (shared with ``platoon evaluate --config``)."""
    p.add_argument("--policy", action="append", default=None, metavar="SPEC",
                   help="add a policy to every condition (repeat): paper, pure_pursuit, random, zero, a shipped "
                        "policy's name, PATH.zip, a run folder, or module:attr")
    p.add_argument("--runs", default=None, metavar="DIR",
                   help="the models of the experiment's 'learned' policy: the --out of platoon train --config FILE "
                        "(one run, or a folder of seed runs: one policy learned.seed_<k> per seed)")
    p.add_argument("--condition", action="append", default=None, metavar="NAME",
                   help="only this condition (repeat); the default is every condition of the experiment")
    p.add_argument("--no-shield", dest="shield", action="store_false", default=True,
                   help="run the learned policies without the speed governor's safety shield")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the benchmark folder (created; a folder of an earlier run of the same benchmark continues it)")
    p.add_argument("--overwrite", action="store_true",
                   help="recompute the cells of --out that hold results of another setup")
    p.add_argument("--jobs", type=int_arg("--jobs", 1, 1024), default=1,
                   help="cells at the same time, each in a worker process (with --ray: local Ray's CPUs)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run the cells as Ray tasks: 'local' (a local Ray with --jobs CPUs), 'auto' or HOST:PORT")
    p.add_argument("--no-progress", dest="progress", action="store_false", default=True, help="no progress bar")


def add_benchmark_arguments(p: argparse.ArgumentParser) -> None:
    from platoon_cli.train import add_experiment_arguments

    p.epilog = EXIT_STATUS_HELP
    p.add_argument("--suite", choices=("quick", "full"), default=None,
                   help="a suite of the source tree: training/suites/quick.toml (a subset, minutes) or full.toml")
    add_experiment_arguments(p)
    add_run_arguments(p)


def _reproduce(args: argparse.Namespace, prog: str, source: list[str]) -> list[str]:
    """The command that reproduces the numbers: what changes them, without --out and the run options."""
    cmd = ["platoon"]
    for module in getattr(args, "imports", []) or []:
        cmd += ["--import", module]
    cmd += [prog.split()[-1], *source]
    for item in args.set or []:
        cmd += ["--set", item]
    for spec in args.policy or []:
        cmd += ["--policy", spec]
    if args.runs:
        cmd += ["--runs", args.runs]
    for name in args.condition or []:
        cmd += ["--condition", name]
    if not args.shield:
        cmd.append("--no-shield")
    return cmd


def run_plan(args: argparse.Namespace, experiment, prog: str, source: list[str]) -> int:
    """Plan, check, run and report (``platoon benchmark`` and ``platoon evaluate --config``)."""
    from training.benchmark import CELLS_DIR, plan_benchmark, run_benchmark

    if args.ray is not None and not args.ray.strip():
        raise CliError("--ray must be 'local', 'auto' or HOST:PORT")
    if not args.shield:
        experiment = dataclasses.replace(experiment, conditions=tuple(
            dataclasses.replace(c, safety_shield=False) for c in experiment.conditions))
    plan = plan_benchmark(experiment, extra_policies=args.policy or (), runs=args.runs, only=args.condition or ())
    out = Path(args.out)
    try:
        with GracefulInterrupt(prog, NOTICE) as stop:
            summary = run_benchmark(plan, out, jobs=args.jobs, ray_address=args.ray, imports=args.imports,
                                    should_stop=lambda: stop.requested, progress=args.progress,
                                    overwrite=args.overwrite, command=_reproduce(args, prog, source))
    except KeyboardInterrupt:
        kept = len(list((out / CELLS_DIR).rglob("*.json"))) if (out / CELLS_DIR).is_dir() else 0
        raise Interrupted(f"kept {kept} finished cells in {out}; run the same command again to continue") from None
    if not summary["complete"]:
        raise Interrupted(f"kept {summary['done'] + summary['skipped']} of {summary['total']} cells in {out}; run the "
                          "same command again to continue")
    text = (out / "results.md").read_text()
    start = text.find("## Leaderboard")
    end = text.find("## Per condition")
    print(text[start:end].rstrip() if start >= 0 else text[:2000])
    print(f"\n{summary['done']} cells played, {summary['skipped']} already there, in {summary['wall_time_s']:.0f} s; "
          f"wrote {out / 'results.md'}, results.json, statistics.json, plots/")
    return 0


def run_from_args(args: argparse.Namespace) -> int:
    from platoon_cli.train import experiment_from_args
    from training.benchmark import suite_path

    if (args.suite is None) == (args.config is None):
        raise CliError("give --suite quick|full or --config FILE (one of them)")
    if args.suite is not None:
        args.config = str(suite_path(args.suite))
        source = ["--suite", args.suite]
    else:
        source = ["--config", args.config]
    return run_plan(args, experiment_from_args(args, {}), PROG, source)


def register_cli(subparsers: Any) -> None:
    from platoon_cli.train import TRAIN_EXTRA

    p = subparsers.add_parser("benchmark", help="policies x conditions x held-out seeds, with confidence intervals",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_benchmark_arguments(p)
    p.set_defaults(func=requires("stable_baselines3", TRAIN_EXTRA, run_from_args))
