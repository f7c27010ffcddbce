"""``platoon demo``, ``platoon slam-log``, ``platoon train``, ``platoon evaluate``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from platoon_env.cli_support import ArgumentParser

__all__ = ["main", "build_parser"]


def build_parser() -> ArgumentParser:
    from platoon_env import __version__

    parser = ArgumentParser(prog="platoon", description=(
        "Leader-follower platooning of differential-drive robots with laser-based SLAM "
        "(Esaka et al.): run the paper's experiment, SLAM on real laser logs, train and evaluate policies."))
    parser.add_argument("--version", action="version", version=f"platoon_env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    from platoon_cli import demo
    from platoon_env.slam import logrun
    from training import cli as training_cli

    demo.register_cli(sub)
    logrun.register_cli(sub)
    training_cli.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"platoon {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
