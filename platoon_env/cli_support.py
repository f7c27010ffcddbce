"""What every command-line entry of the project shares (the ``platoon`` command in
:mod:`platoon_cli` and the ``python -m training.*`` scripts): an argparse parser whose errors are
one line with exit status 2, no usage dump and no traceback."""

from __future__ import annotations

import argparse
import sys

__all__ = ["ArgumentParser", "fail"]


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (``prog: error: message``, exit status 2)."""

    def error(self, message: str):  # noqa: D401
        self.exit(2, f"{self.prog}: error: {message}\n")


def fail(prog: str, message: str) -> int:
    """Print ``prog: error: message`` (first line of the message only) on stderr; returns 2."""
    line = str(message).splitlines()[0] if str(message) else "failed"
    print(f"{prog}: error: {line}", file=sys.stderr)
    return 2
