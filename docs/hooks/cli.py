"""MkDocs hook: the command-line reference, generated from the argparse parser at build time.

The marker line ``<!-- cli-reference -->`` on a page becomes ``platoon --help`` and, for every
subcommand of :func:`platoon_cli.main.build_parser`, a section with its ``--help`` as the terminal
prints it (at a fixed width of 100 columns, so the page does not depend on the build's terminal).
"""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import contextmanager
from pathlib import Path

MARKER = "<!-- cli-reference -->"
WIDTH = 100


@contextmanager
def _columns(width: int):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width + 2)  # argparse wraps at COLUMNS - 2
    try:
        yield
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            return {name: (helps.get(name, ""), sub) for name, sub in action.choices.items()}
    return {}


def reference() -> str:
    from platoon_cli.main import build_parser

    parser = build_parser()
    with _columns(WIDTH):
        parts = ["## platoon", "", "```text", parser.format_help().rstrip(), "```"]
        for name, (summary, sub) in _subcommands(parser).items():
            parts += ["", f"## platoon {name}", "", summary[:1].upper() + summary[1:] + ".", "", "```text",
                      sub.format_help().rstrip(), "```"]
    return "\n".join(parts)


def on_config(config, **kwargs):
    root = str(Path(config.config_file_path).resolve().parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    return config


def on_page_markdown(markdown: str, page, config, files, **kwargs) -> str:
    if MARKER not in markdown:
        return markdown
    return markdown.replace(MARKER, reference())
