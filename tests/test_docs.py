"""Every ```python block of the documentation (docs/**/*.md) and of README.md runs as written.

The blocks run one after the other in one child process (a timeout for all of them), each in a
fresh namespace — a block must run on its own, as a reader would paste it — in an empty temporary
folder. A block is left out only if the line before its fence is the marker
``<!-- no-run: REASON -->``, for blocks that need a trained model or minutes of compute;
:func:`test_opt_outs_are_marked_and_explained` lists them.

The generators of the site's reference pages (docs/hooks) are tested here too when MkDocs is
installed (the ``docs`` extra): each generated table names what the code defines.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NO_RUN = re.compile(r"^<!-- no-run: (\S.*\S) -->$")
FENCE = re.compile(r"^(\s*)```(\w*)\s*$")
TIMEOUT_S = 900


@dataclass(frozen=True)
class Block:
    path: str  # relative to the repository
    line: int  # of the opening fence
    code: str
    opt_out: str | None  # the no-run reason

    @property
    def id(self) -> str:
        return f"{self.path}:{self.line}"


def doc_files() -> list[Path]:
    docs = sorted(p for p in (ROOT / "docs").rglob("*.md") if "hooks" not in p.relative_to(ROOT / "docs").parts)
    return [ROOT / "README.md", *docs]


def blocks_of(path: Path) -> list[Block]:
    lines = path.read_text(encoding="utf-8").split("\n")
    out: list[Block] = []
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, lang = m.groups()
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == "```"), None)
        assert end is not None, f"{path}:{i + 1}: unclosed code fence"
        if lang == "python":
            before = next((lines[j].strip() for j in range(i - 1, -1, -1) if lines[j].strip()), "")
            marker = NO_RUN.match(before)
            code = textwrap.dedent("\n".join(lines[i + 1:end]))
            out.append(Block(str(path.relative_to(ROOT)), i + 1, code, marker.group(1) if marker else None))
        i = end + 1
    return out


ALL_BLOCKS = [b for f in doc_files() for b in blocks_of(f)]
RUNNABLE = [b for b in ALL_BLOCKS if b.opt_out is None]

DRIVER = """
import json, sys, time, traceback
blocks, out = json.loads(sys.stdin.read()), sys.argv[1]
results = {}
for b in blocks:
    t0 = time.perf_counter()
    try:
        exec(compile(b["code"], b["id"], "exec"), {"__name__": "__main__"})
        results[b["id"]] = {"ok": True, "s": time.perf_counter() - t0}
    except BaseException:
        results[b["id"]] = {"ok": False, "error": traceback.format_exc(), "s": time.perf_counter() - t0}
    with open(out, "w") as f:
        json.dump(results, f)
"""


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, dict]:
    work = tmp_path_factory.mktemp("doc_blocks")
    out = work / "results.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "MPLBACKEND": "Agg"}
    payload = json.dumps([{"id": b.id, "code": b.code} for b in RUNNABLE])
    proc = subprocess.run([sys.executable, "-c", DRIVER, str(out)], input=payload, cwd=work, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    found = json.loads(out.read_text()) if out.is_file() else {}
    assert proc.returncode == 0 or found, f"the block runner failed:\n{proc.stderr[-3000:]}"
    return found


def test_the_docs_have_code_blocks():
    assert len(RUNNABLE) >= 10
    assert {b.path for b in RUNNABLE} >= {"README.md", "docs/index.md", "docs/environment.md", "docs/faults.md",
                                          "docs/slam-logs.md"}


@pytest.mark.parametrize("block", RUNNABLE, ids=[b.id for b in RUNNABLE])
def test_code_block_runs(block, results):
    result = results.get(block.id)
    assert result is not None, f"{block.id} did not run (an earlier block hung or killed the runner)"
    assert result["ok"], f"{block.id} raised:\n{result['error']}"


def test_opt_outs_are_marked_and_explained():
    for f in doc_files():
        lines = f.read_text(encoding="utf-8").split("\n")
        for i, line in enumerate(lines):
            if line.strip().startswith("<!-- no-run"):
                assert NO_RUN.match(line.strip()), f"{f}:{i + 1}: write <!-- no-run: REASON -->"
                following = next((x for x in lines[i + 1:] if x.strip()), "")
                assert following.strip() == "```python", f"{f}:{i + 1}: a no-run marker must precede a python block"
    opted = [(b.id, b.opt_out) for b in ALL_BLOCKS if b.opt_out]
    assert len(opted) <= 3, opted  # only for a trained model or minutes of compute


# ---------------------------------------------------------------- the site's generators


def _hook(name: str):
    pytest.importorskip("mkdocs", reason="the docs extra is not installed")
    spec = importlib.util.spec_from_file_location(f"docs_hook_{name}", ROOT / "docs" / "hooks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_tables_name_what_the_code_defines():
    from platoon_env.config import EnvConfig, ObservationConfig, RewardConfig
    from platoon_env.task.observation import default_observation
    from platoon_env.task.record import INFO_FIELDS, RECORD_FIELDS
    from platoon_env.task.reward import BUILTIN_REWARDS

    tables = _hook("tables")
    info = tables.info_table()
    assert all(f"`{k}`" in info for k in INFO_FIELDS) and "`reward_terms`" in info
    assert all(f"`{f.name}`" in tables.record_table() for f in RECORD_FIELDS)
    obs = tables.observation_table()
    assert all(f"`{t.name}`" in obs for t in default_observation(ObservationConfig()))
    reward = tables.reward_table()
    assert all(f"`{name}`" in reward for name in BUILTIN_REWARDS) and "`episode_end`" in reward
    assert f"| `collision_penalty` | {RewardConfig().collision_penalty:g} |" in reward
    assert "| `scenario` | `'paper'` |" in tables.spec_table("EnvConfig") and EnvConfig().scenario == "paper"
    assert "| 403–525 | 0 | 2 | 0 | 4 |" in tables.formation_table()  # Table 1 of the paper
    page = tables.on_page_markdown("a\n<!-- generated: spec SafetySpec -->\nb", page=None, config=None, files=None)
    assert "`standoff_m`" in page and "<!--" not in page


def test_generated_cli_reference_has_every_command():
    from platoon_cli.main import build_parser

    text = _hook("cli").reference()
    parser = build_parser()
    names = next(a.choices for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict))
    assert set(names) == {"demo", "slam-log", "train", "evaluate", "rllib", "benchmark"}
    for name in names:
        assert f"## platoon {name}\n" in text and f"usage: platoon {name}" in text


def test_generated_api_pages_cover_every_public_module():
    api = _hook("api")
    pages = api.pages(ROOT)
    rendered = "\n".join(body for _title, body in pages.values())
    for py in (ROOT / "platoon_env").rglob("*.py"):
        module = ".".join(py.relative_to(ROOT).with_suffix("").parts)
        if py.name != "__init__.py" and "__pycache__" not in py.parts and not any(
                part.startswith("_") for part in module.split(".")):
            assert f"::: {module}\n" in rendered, module
