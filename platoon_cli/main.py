"""``platoon demo``, ``platoon slam-log``, ``platoon train``, ``platoon evaluate``, ``platoon rllib``.

Every command follows :mod:`platoon_cli.support`: exit status 0 when done, 2 for bad input (one
line ``platoon CMD: error: ...`` on stderr, before anything is written), 130 when interrupted by
Ctrl-C (one line ``platoon CMD: interrupted: ...`` saying what was kept). ``--out`` is checked
before any work; an existing non-empty ``--out`` is only replaced with ``--overwrite``; results are
written under temporary names and renamed into place when complete.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from platoon_cli.support import EXIT_STATUS_HELP, ArgumentParser, fail, run_command

__all__ = ["main", "build_parser"]


def build_parser() -> ArgumentParser:
    from platoon_env import __version__

    parser = ArgumentParser(prog="platoon", description=(
        "Leader-follower platooning of differential-drive robots with laser-based SLAM "
        "(Esaka et al.): run the paper's experiment, SLAM on real laser logs, train and evaluate policies."),
        epilog=EXIT_STATUS_HELP)
    parser.add_argument("--version", action="version", version=f"platoon_env {__version__}")
    parser.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                        help="import MODULE first (repeat): a module of yours that registers scenarios or tasks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    from platoon_cli import benchmark, demo, evaluate, rllib, slam_log, train

    demo.register_cli(sub)
    slam_log.register_cli(sub)
    train.register_cli(sub)
    evaluate.register_cli(sub)
    rllib.register_cli(sub)
    benchmark.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    args.argv = list(sys.argv[1:] if argv is None else argv)
    prog = f"platoon {args.command}"
    for module in args.imports:
        try:
            importlib.import_module(module)
        except Exception as exc:  # any failure of the user's module: one line, exit status 2
            return fail(prog, f"--import {module}: {type(exc).__name__}: {exc}")
    return run_command(prog, args.func, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
