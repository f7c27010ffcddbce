"""Files written whole or not at all, for every writer of the project (library and commands).

:func:`atomic_path`, :func:`atomic_write_text`, :func:`atomic_write_bytes` and
:func:`atomic_save_json` write under a temporary name ``.STEM.tmp-PID-XXXX.SUFFIX`` in the same
folder and rename into place when complete, so no file that looks complete is ever half-written.
:func:`deferred_interrupt` holds Ctrl-C back while a few such files are renamed into place, so a
set of files that belong together is never left half-replaced. JSON is written strictly
(:func:`strict_json`): a figure that is undefined is ``null``, never a bare ``NaN``.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["temp_path", "atomic_path", "atomic_write_bytes", "atomic_write_text", "atomic_save_json", "strict_json",
           "deferred_interrupt", "remove_path"]


def strict_json(data: Any) -> Any:
    """``data`` with every non-finite float (NaN, inf) replaced by None (JSON ``null``), through dicts,
    lists and tuples; numpy scalars become Python numbers."""
    if isinstance(data, dict):
        return {k: strict_json(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [strict_json(v) for v in data]
    if hasattr(data, "item") and callable(data.item) and getattr(data, "ndim", None) == 0:
        data = data.item()
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def temp_path(path: str | os.PathLike) -> Path:
    """The temporary name :func:`atomic_path` writes ``path`` under (same folder and suffix)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}-{secrets.token_hex(3)}{path.suffix}")


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yields a temporary path beside ``path`` (same suffix, so writers that look at it still work);
    renames it to ``path`` when the block ends normally, deletes it when the block raises."""
    final = Path(path)
    tmp = temp_path(final)
    try:
        yield tmp
    except BaseException:
        remove_path(tmp)
        raise
    if not tmp.exists():
        raise FileNotFoundError(f"{final}: the writer did not create {tmp.name}")
    os.replace(tmp, final)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)
    return Path(path)


def atomic_save_json(path: str | os.PathLike, data: Any) -> Path:
    """``data`` as strict JSON (:func:`strict_json`: non-finite floats as ``null``; other non-JSON
    values as ``str``), indented, written atomically."""
    text = json.dumps(strict_json(data), indent=2, default=str, allow_nan=False)
    return atomic_write_text(path, text + "\n")


def remove_path(path: Path) -> None:
    """Delete a file or a folder tree if it is there (errors ignored)."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    except OSError:
        pass


@contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Hold Ctrl-C back during the block (a few renames or saves); a Ctrl-C that came meanwhile is
    raised as ``KeyboardInterrupt`` when it ends. Does nothing outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)
    if got:
        raise KeyboardInterrupt
