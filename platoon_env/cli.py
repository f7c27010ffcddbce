"""The ``platoon`` command: ``platoon demo``, ``platoon slam-log``, ``platoon train``, ``platoon evaluate``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump, no traceback)."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from platoon_env import __version__

    parser = _Parser(prog="platoon", description=(
        "Leader-follower platooning of differential-drive robots with laser-based SLAM "
        "(Esaka et al.): run the paper's experiment, SLAM on real laser logs, train and evaluate policies."))
    parser.add_argument("--version", action="version", version=f"platoon_env {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    from platoon_env import demo

    demo.register_cli(sub)
    try:
        from platoon_env.slam import logrun
    except ImportError:  # pragma: no cover
        logrun = None
    if logrun is not None and hasattr(logrun, "register_cli"):
        logrun.register_cli(sub)
    try:
        from training import cli as training_cli
    except ImportError:  # training/ is part of the install; its extras may be missing
        training_cli = None
    if training_cli is not None:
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
