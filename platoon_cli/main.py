"""``platoon demo``, ``platoon slam-log``, ``platoon train``, ``platoon evaluate``.

Every command follows :mod:`platoon_env.cli_support`: exit status 0 when done, 2 for bad input (one
line ``platoon CMD: error: ...`` on stderr, before anything is written), 130 when interrupted by
Ctrl-C (one line ``platoon CMD: interrupted: ...`` saying what was kept). ``--out`` is checked
before any work; an existing non-empty ``--out`` is only replaced with ``--overwrite``; results are
written under temporary names and renamed into place when complete.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from platoon_env.cli_support import EXIT_STATUS_HELP, ArgumentParser, run_command

__all__ = ["main", "build_parser"]


def build_parser() -> ArgumentParser:
    from platoon_env import __version__

    parser = ArgumentParser(prog="platoon", description=(
        "Leader-follower platooning of differential-drive robots with laser-based SLAM "
        "(Esaka et al.): run the paper's experiment, SLAM on real laser logs, train and evaluate policies."),
        epilog=EXIT_STATUS_HELP)
    parser.add_argument("--version", action="version", version=f"platoon_env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    from platoon_cli import demo, slam_log
    from training import cli as training_cli

    demo.register_cli(sub)
    slam_log.register_cli(sub)
    training_cli.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run_command(f"platoon {args.command}", args.func, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
