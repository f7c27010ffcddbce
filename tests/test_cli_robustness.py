"""The ``platoon`` commands on bad input and Ctrl-C: one line on stderr, exit status 2 (bad input)
or 130 (interrupted), no traceback, and nothing left behind that looks complete.

Ctrl-C is simulated by raising ``KeyboardInterrupt`` from a monkeypatched step, never with a signal.
"""

from __future__ import annotations

import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from platoon_cli import main
from platoon_env.cli_support import (
    EXIT_INTERRUPTED,
    CliError,
    GracefulInterrupt,
    Interrupted,
    OutputDir,
    atomic_path,
    atomic_write_text,
)


def run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(err: str, *needles: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def leftovers(folder: Path) -> list[str]:
    """Hidden staging / temporary names left in ``folder`` (recursively)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob(".*") if ".partial-" in p.name
                  or ".tmp-" in p.name or ".replaced-" in p.name or ".old-" in p.name)


# ---------------------------------------------------------------------- cli_support
def test_atomic_path_renames_only_a_complete_file(tmp_path):
    target = tmp_path / "model.zip"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".zip" and tmp.parent == tmp_path and tmp.name.startswith(".model.tmp-")
        tmp.write_bytes(b"complete")
    assert target.read_bytes() == b"complete"
    with pytest.raises(KeyboardInterrupt), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"complete" and leftovers(tmp_path) == []
    atomic_write_text(tmp_path / "a.json", "{}")
    assert (tmp_path / "a.json").read_text() == "{}"


def test_output_dir_checks_before_creating_anything(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("x")
    with pytest.raises(CliError, match="exists and is not a folder"):
        OutputDir(tmp_path / "file")
    with pytest.raises(CliError, match="is a file, not a folder"):
        OutputDir(tmp_path / "file" / "sub" / "out")
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    with pytest.raises(CliError, match=r"is not empty \(1 entries\); pass --overwrite"):
        OutputDir(full)
    with pytest.raises(CliError, match="does not look like an output of `platoon demo`"):
        OutputDir(full, overwrite=True, signature=("summary.json",), command="platoon demo")
    monkeypatch.chdir(full)
    (full / "summary.json").write_text("{}")
    with pytest.raises(CliError, match="current folder"):
        OutputDir(".", overwrite=True, signature=("summary.json",))
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(CliError, match="cannot write in"):
        OutputDir(tmp_path / "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "full"]


@pytest.mark.parametrize("staged", [True, False])
def test_output_dir_replaces_a_previous_output_as_a_whole(tmp_path, staged):
    out = tmp_path / "a" / "b" / "out"
    with OutputDir(out, staged=staged) as folder:
        (folder / "summary.json").write_text("old")
        (folder / "old_only.txt").write_text("old")
    assert sorted(p.name for p in out.iterdir()) == ["old_only.txt", "summary.json"]
    # a failed / interrupted replacement leaves the old output as it was
    with pytest.raises(Interrupted, match=r"nothing written to .*out \(its previous contents are kept\)"):
        with OutputDir(out, overwrite=True, signature=("summary.json",), staged=staged) as folder:
            (folder / "summary.json").write_text("new, half")
            raise KeyboardInterrupt
    assert (out / "summary.json").read_text() == "old" and (out / "old_only.txt").is_file()
    with pytest.raises(ValueError), OutputDir(out, overwrite=True, signature=("summary.json",), staged=staged):
        raise ValueError("bad")
    assert (out / "summary.json").read_text() == "old"
    # a complete replacement: no old file mixes with the new ones
    with OutputDir(out, overwrite=True, signature=("summary.json",), staged=staged) as folder:
        (folder / "summary.json").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"] and (out / "summary.json").read_text() == "new"
    assert leftovers(tmp_path) == []
    # the folders it had to create are removed again when nothing is written
    fresh = tmp_path / "x" / "y" / "z"
    with pytest.raises(Interrupted), OutputDir(fresh, staged=staged):
        raise KeyboardInterrupt
    assert not (tmp_path / "x").exists()


def test_graceful_interrupt_requests_then_interrupts(capsys):
    stop = GracefulInterrupt("platoon train")
    with stop:
        stop.handle()
        assert stop.requested
        with pytest.raises(KeyboardInterrupt):
            stop.handle()
    assert "platoon train: Ctrl-C: stopping" in capsys.readouterr().err


# ---------------------------------------------------------------------- slam-log
def _scan_line(k: int, x: float, n_beams: int = 181) -> str:
    ranges = " ".join(f"{3.0 + 0.5 * np.sin(0.1 * j + 0.05 * k):.3f}" for j in range(n_beams))
    t = 100.0 + 0.5 * k
    return f"FLASER {n_beams} {ranges} {x} 0 0 {x} 0 0 {t} host {t}\n"


def _small_log(path: Path, n: int = 30, corrupt: dict[int, float] | None = None, gz: bool = False) -> Path:
    text = "".join(_scan_line(k, (corrupt or {}).get(k, 0.1 * k)) for k in range(n))
    if gz:
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return path


def test_slam_log_truncated_gzip_is_one_line(tmp_path, capsys):
    log = _small_log(tmp_path / "x.log.gz", n=300, gz=True)
    log.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    code, _, err = run(["slam-log", log, "--out", tmp_path / "o"], capsys)
    assert code == 2
    assert_one_line(err, "platoon slam-log: error:", "truncated or corrupt gzip file")
    assert not (tmp_path / "o").exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("bad_x", [1e4, 1e6])
def test_slam_log_skips_a_corrupt_odometry_value(tmp_path, capsys, bad_x):
    log = _small_log(tmp_path / "x.log", corrupt={12: bad_x})
    code, out, err = run(["slam-log", log, "--out", tmp_path / "o"], capsys)
    assert code == 0, err
    assert_one_line(err, "platoon slam-log: warning:", "skipped 1 of 30 FLASER", "line 13")
    assert "29 scans" in out and "1 implausible log lines skipped" in out
    assert (tmp_path / "o" / "map.pgm").stat().st_size < 1_000_000  # 169 MB before
    summary = (tmp_path / "o" / "summary.yaml").read_text()
    assert "skipped_log_lines" in summary and "line: 13" in summary


def test_slam_log_checks_out_before_reading_the_log(tmp_path, capsys, monkeypatch):
    from platoon_env.slam import logrun

    monkeypatch.setattr(logrun, "run_log", lambda *a, **k: pytest.fail("the log was read"))
    log = _small_log(tmp_path / "x.log")
    (tmp_path / "file").write_text("precious")
    code, _, err = run(["slam-log", log, "--out", tmp_path / "file"], capsys)
    assert code == 2 and (tmp_path / "file").read_text() == "precious"
    assert_one_line(err, "--out", "exists and is not a folder")
    code, _, err = run(["slam-log", log, "--out", tmp_path / "file" / "sub"], capsys)
    assert code == 2
    assert_one_line(err, "is a file, not a folder")


def test_slam_log_refuses_a_non_empty_out_unless_overwrite(tmp_path, capsys):
    log = _small_log(tmp_path / "x.log")
    out = tmp_path / "o"
    assert run(["slam-log", log, "--out", out], capsys)[0] == 0
    (out / "stale.txt").write_text("from an older run")
    code, _, err = run(["slam-log", log, "--out", out], capsys)
    assert code == 2
    assert_one_line(err, "is not empty", "--overwrite")
    code, _, err = run(["slam-log", log, "--out", out, "--overwrite"], capsys)
    assert code == 0, err
    assert not (out / "stale.txt").exists() and (out / "map.yaml").is_file()
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    code, _, err = run(["slam-log", log, "--out", other, "--overwrite"], capsys)
    assert code == 2 and (other / "thesis.tex").read_text() == "precious"
    assert_one_line(err, "does not look like an output of `platoon slam-log`")


def test_slam_log_ctrl_c_keeps_the_previous_output(tmp_path, capsys, monkeypatch):
    from platoon_env.slam import logrun

    log = _small_log(tmp_path / "x.log")
    out = tmp_path / "o"
    assert run(["slam-log", log, "--out", out], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = logrun.run_log

    def interrupted(log_path, out_dir, **kw):
        real(log_path, out_dir, **kw)  # writes everything into the staging folder ...
        raise KeyboardInterrupt  # ... and is interrupted before the swap

    monkeypatch.setattr(logrun, "run_log", interrupted)
    code, _, err = run(["slam-log", log, "--out", out, "--overwrite", "--seed", "3"], capsys)
    assert code == EXIT_INTERRUPTED
    assert_one_line(err, "platoon slam-log: interrupted: nothing written to", "previous contents are kept")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before and leftovers(tmp_path) == []


@pytest.mark.parametrize("argv, needle", [
    (["--cell", "1e-4"], "--cell 1e-4: SlamConfig.cell_size_m must be in [0.01, 5] m, got 0.0001"),
    (["--cell", "0.015", "--preset", "improved"], "SlamConfig.window_cells must be <= 2000, got 2667"),
    (["--cell", "nan"], "--cell must be a positive number"),
])
def test_slam_log_bad_cell_sizes(tmp_path, capsys, argv, needle):
    log = _small_log(tmp_path / "x.log")
    code, _, err = run(["slam-log", log, "--out", tmp_path / "o", *argv], capsys)
    assert code == 2
    assert_one_line(err, needle)
    assert not (tmp_path / "o").exists()


def test_slam_log_refuses_a_map_too_large_for_memory(tmp_path, capsys):
    log = tmp_path / "far.log"
    # a plausible walk (2.5 m per 0.5 s) over 1.25 km: at 0.01 m cells a map of 1e10 cells
    log.write_text("".join(_scan_line(k, 2.5 * k) for k in range(500)))
    code, _, err = run(["slam-log", log, "--out", tmp_path / "o", "--cell", "0.01"], capsys)
    assert code == 2
    assert_one_line(err, "far.log spans 1248 m x 0 m", "cells, more than 2e+07; use larger cells")


def test_slam_log_help_documents_the_behaviour(capsys):
    with pytest.raises(SystemExit):
        main(["slam-log", "--help"])
    text = capsys.readouterr().out
    for needle in ("--overwrite", "exit status", "130", "temporary name", "skipped"):
        assert needle in text, needle
