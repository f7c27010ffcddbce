"""What every command-line entry of the project shares (the ``platoon`` command in
:mod:`platoon_cli`).

**Exit status.** 0: done. 2: bad input — a bad option value, an unusable ``--out``, a malformed or
implausible input file — reported as one line ``prog: error: message`` on stderr (no usage dump,
no traceback), always before the command has written anything. 130 (= 128 + SIGINT, the shell's
convention): interrupted by Ctrl-C, reported as one line ``prog: interrupted: what was kept``.

**Output folders** (:class:`OutputDir`). ``--out`` is checked before any work: it must be a folder
or not exist yet, its nearest existing ancestor must be a writable folder, and an existing
non-empty folder is refused unless ``--overwrite`` is given — and even then only if it looks like
an earlier output of the same command (it holds one of the command's own files), so a mistyped
``--out ~`` never deletes anything. With ``--overwrite`` the previous output is replaced as a
whole: old files never mix with new ones. A *staged* command (``demo``, ``slam-log``,
``evaluate``) writes into a fresh hidden sibling folder ``.NAME.partial-XXXX`` and swaps it in
only when everything is written; an interrupted or failed run removes it and leaves ``--out`` as
it was. ``train`` writes in place (TensorBoard can follow it); a previous run is moved aside to
``.NAME.replaced-XXXX`` and deleted once the new run has saved a model (restored if it never does).

**Single files** are written by :mod:`platoon_env.util.files` (temporary name, renamed into
place when complete), so no file that looks complete is ever half-written.

**Ctrl-C.** :func:`run_command` turns a ``KeyboardInterrupt`` into the one-line message and exit
status 130; :class:`Interrupted` carries what was kept. :class:`GracefulInterrupt` makes the first
Ctrl-C only *request* a stop (a long loop polls ``requested`` and stops at a clean point), the
second one interrupts at once; :func:`deferred_interrupt` holds Ctrl-C back while a few files are
being renamed into place.
"""

from __future__ import annotations

import argparse
import os
import secrets
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from platoon_env.util.files import deferred_interrupt, remove_path

__all__ = ["ArgumentParser", "fail", "run_command", "CliError", "Interrupted", "OutputDir", "GracefulInterrupt",
           "EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_STATUS_HELP", "int_arg", "float_arg", "requires"]

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
#: the paragraph every command's --help ends with
EXIT_STATUS_HELP = ("exit status: 0 done; 2 bad input (one line 'error: ...' on stderr, nothing written); "
                    "130 interrupted by Ctrl-C (one line 'interrupted: ...' saying what was kept)")

#: errors that are the user's input, not a bug: one line and exit status 2
_INPUT_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, KeyError, EOFError, MemoryError,
                                                  ImportError)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (``prog: error: message``, exit status 2)."""

    def error(self, message: str):  # noqa: D401
        self.exit(EXIT_ERROR, f"{self.prog}: error: {message}\n")


class CliError(ValueError):
    """Bad input found by a command (one line, exit status 2)."""


class Interrupted(KeyboardInterrupt):
    """A Ctrl-C that a command has handled; the message says what was kept."""


def _one_line(exc: BaseException | str) -> str:
    if isinstance(exc, BaseException):
        text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        if isinstance(exc, MemoryError):
            text = f"out of memory{': ' + text if text else ''}"
        if not text.strip():
            text = type(exc).__name__
    else:
        text = str(exc)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0] if lines else "failed"


def fail(prog: str, message: BaseException | str) -> int:
    """Print ``prog: error: message`` (first line of the message only) on stderr; returns 2."""
    print(f"{prog}: error: {_one_line(message)}", file=sys.stderr)
    return EXIT_ERROR


def run_command(prog: str, func: Callable[[Any], int | None], args: Any) -> int:
    """``func(args)`` with the exit-status convention of the module docstring."""
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt as exc:
        what = str(exc) if isinstance(exc, Interrupted) and str(exc) else "stopped before anything was written"
        print(f"{prog}: interrupted: {what}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _INPUT_ERRORS as exc:
        return fail(prog, exc)


def requires(module: str, hint: str, run: Callable[[Any], int]) -> Callable[[Any], int]:
    """``run`` behind an import check: if ``module`` cannot be imported the command fails in one line
    naming ``hint`` (what to install) instead of a traceback."""

    def func(args: Any) -> int:
        try:
            __import__(module)
        except ImportError as exc:
            return fail(f"platoon {args.command}", f"{hint} ({exc})")
        return run(args)

    return func


# ---------------------------------------------------------------------- argparse types
def int_arg(option: str, minimum: int | None = None, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` accepting an integer in ``[minimum, maximum]``; the error names the option."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} must be an integer, got {text!r}") from None
        if minimum is not None and value < minimum or maximum is not None and value > maximum:
            lo = "" if minimum is None else f">= {minimum}"
            hi = "" if maximum is None else f"<= {maximum}"
            raise argparse.ArgumentTypeError(f"{option} must be an integer {' and '.join(x for x in (lo, hi) if x)}"
                                             f", got {text!r}")
        return value

    parse.__name__ = option  # argparse names the type in some messages
    return parse


def float_arg(option: str, minimum: float | None = None, maximum: float | None = None, *,
              min_open: bool = False) -> Callable[[str], float]:
    """An argparse ``type`` accepting a finite number in ``[minimum, maximum]`` (``(minimum, ...`` with
    ``min_open``)."""
    import math

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        bad = not math.isfinite(value)
        if minimum is not None and (value <= minimum if min_open else value < minimum):
            bad = True
        if maximum is not None and value > maximum:
            bad = True
        if bad:
            lo = "" if minimum is None else f"{'>' if min_open else '>='} {minimum:g}"
            hi = "" if maximum is None else f"<= {maximum:g}"
            raise argparse.ArgumentTypeError(f"{option} must be a number {' and '.join(x for x in (lo, hi) if x)}"
                                             f", got {text!r}")
        return value

    parse.__name__ = option
    return parse


# ---------------------------------------------------------------------- output folder
class OutputDir:
    """The guard of a command's output folder (see the module docstring).

    The constructor only checks (nothing is created, so a bad ``--out`` fails before any work);
    ``with guard as folder:`` creates the folder to write into (the staging folder, or ``path``
    itself when not ``staged``), commits it when the block ends normally and undoes everything when
    it raises (a ``KeyboardInterrupt`` becomes :class:`Interrupted` saying so). A command that keeps
    a partial result on Ctrl-C calls :meth:`commit` itself before raising :class:`Interrupted`.

    Args:
        path: the ``--out`` value.
        overwrite: ``--overwrite`` was given.
        signature: file names of the command's own output; an existing folder holding none of them is
            never replaced.
        command: the command's name, for messages (``"platoon demo"``).
        staged: write into a staging folder swapped in on commit (else in place).
        option: the option's name, for messages.
    """

    def __init__(self, path: str | os.PathLike, *, overwrite: bool = False, signature: Sequence[str] = (),
                 command: str = "platoon", staged: bool = True, option: str = "--out") -> None:
        self.path = Path(path)
        self.overwrite = bool(overwrite)
        self.signature = tuple(signature)
        self.command = command
        self.staged = staged
        self.option = option
        self.folder: Path | None = None  # where the command writes (set by open)
        self.committed = False
        self._stage: Path | None = None
        self._aside: Path | None = None
        self._created: list[Path] = []  # folders open() created, outermost first
        self._existed = False
        self.check()

    # -- checks (no side effects)
    def check(self) -> None:
        p, opt = self.path, self.option
        if str(p) == "" or str(p).isspace():
            raise CliError(f"{opt} must not be empty")
        if p.exists() and not p.is_dir():
            raise CliError(f"{opt} {p} exists and is not a folder")
        if p.is_dir():
            entries = sorted(e.name for e in p.iterdir())
            if entries and not self.overwrite:
                raise CliError(f"{opt} {p} is not empty ({len(entries)} entries); pass --overwrite to replace "
                               f"its contents, or choose another folder")
            if entries:
                if self.signature and not any((p / name).exists() for name in self.signature):
                    raise CliError(f"{opt} {p} does not look like an output of `{self.command}` (none of "
                                   f"{', '.join(self.signature)}); --overwrite only replaces those: remove it "
                                   f"yourself or choose another folder")
                real, cwd = Path(os.path.realpath(p)), Path(os.getcwd())
                if real == cwd or real in cwd.parents:
                    raise CliError(f"{opt} {p} is the current folder or one of its parents; --overwrite will not "
                                   f"replace it")
        anc = p.parent if not p.exists() else p
        while not anc.exists():
            anc = anc.parent
        if not anc.is_dir():
            raise CliError(f"{opt} {p}: {anc} is a file, not a folder")
        if not os.access(anc, os.W_OK | os.X_OK):
            raise CliError(f"{opt} {p}: cannot write in {anc}")

    # -- life cycle
    def __enter__(self) -> Path:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.committed:
            return
        if exc_type is None:
            self.commit()
            return
        self.abort()
        if issubclass(exc_type, KeyboardInterrupt) and not isinstance(exc, Interrupted):
            kept = " (its previous contents are kept)" if self._existed else ""
            raise Interrupted(f"nothing written to {self.path}{kept}") from None

    def open(self) -> Path:
        """Create the folder to write into; OSError (one line) if that is impossible."""
        p = self.path
        self._existed = p.is_dir()
        parent = p.parent
        missing = []
        while not parent.exists():
            missing.append(parent)
            parent = parent.parent
        for folder in reversed(missing):
            folder.mkdir()
            self._created.append(folder)
        try:
            if self.staged:
                self._stage = Path(tempfile.mkdtemp(prefix=f".{p.name}.partial-", dir=p.parent))
                os.chmod(self._stage, 0o777 & ~_umask())
                self.folder = self._stage
            else:
                if self._existed and any(p.iterdir()):
                    self._aside = p.with_name(f".{p.name}.replaced-{secrets.token_hex(3)}")
                    os.rename(p, self._aside)
                if not p.is_dir():
                    p.mkdir()
                    self._created.append(p)
                self.folder = p
        except BaseException:
            self.abort()
            raise
        return self.folder

    def commit(self) -> None:
        """Make the output final (swap the staging folder in / drop the replaced run)."""
        if self.committed:
            return
        with deferred_interrupt():
            if self.staged and self._stage is not None:
                old = None
                if self.path.is_dir():
                    old = self.path.with_name(f".{self.path.name}.old-{secrets.token_hex(3)}")
                    os.rename(self.path, old)
                os.rename(self._stage, self.path)
                self._stage = None
                if old is not None:
                    remove_path(old)
            if self._aside is not None:
                remove_path(self._aside)
                self._aside = None
            self.committed = True

    def abort(self) -> None:
        """Undo :meth:`open`: remove what this run wrote, put a replaced run back."""
        with deferred_interrupt():
            if self._stage is not None:
                remove_path(self._stage)
                self._stage = None
            if not self.staged and self.folder is not None:
                if self.path in self._created or self._aside is not None:
                    remove_path(self.path)
                    self._created = [c for c in self._created if c != self.path]
                else:  # an empty folder that existed before: empty it again
                    for entry in self.path.iterdir():
                        remove_path(entry)
            if self._aside is not None:
                os.rename(self._aside, self.path)
                self._aside = None
            for folder in reversed(self._created):
                try:
                    folder.rmdir()
                except OSError:
                    pass
            self._created = []


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ---------------------------------------------------------------------- Ctrl-C
class GracefulInterrupt:
    """``with GracefulInterrupt(prog) as stop:`` — the first Ctrl-C sets ``stop.requested`` (and says
    so in one line), a second one raises ``KeyboardInterrupt`` at once. Does nothing outside the main
    thread (signal handlers can only be set there)."""

    def __init__(self, prog: str = "platoon", notice: str = "stopping at the next step, saving what is done "
                                                             "(Ctrl-C again to stop at once)") -> None:
        self.prog = prog
        self.notice = notice
        self.requested = False
        self._previous: Any = None
        self._installed = False

    def handle(self, signum: int = signal.SIGINT, frame: Any = None) -> None:
        """The SIGINT handler (public so that tests can call it without sending a signal)."""
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        if self.notice:
            print(f"\n{self.prog}: Ctrl-C: {self.notice}", file=sys.stderr)

    def __enter__(self) -> GracefulInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self.handle)
            self._installed = True
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous if self._previous is not None else signal.SIG_DFL)
            self._installed = False
