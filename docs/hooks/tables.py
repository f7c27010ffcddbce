"""MkDocs hook: the environment's tables, generated from the code at build time.

A page asks for a table with a marker line ``<!-- generated: NAME -->``; NAME is a key of
:data:`TABLES`. Each table reads the code that defines it, so the pages cannot drift from it:

* ``observation`` — :mod:`platoon_env.task.observation` (names, units, bounds, meanings);
* ``action`` — :class:`platoon_env.task.observation.ActionScaler` on the default robot;
* ``reward`` — the default task's reward terms and rules (:mod:`platoon_env.task.reward`,
  :mod:`platoon_env.task.termination`) and ``spec RewardConfig``;
* ``record`` — every field of the per-step record (:mod:`platoon_env.task.record`);
* ``spec NAME`` — the fields of the dataclass ``platoon_env.config.NAME``: default, unit (the
  comment's ``[unit]``, else the name's suffix) and the comment written beside the field;
* ``formation`` — Table 1 of the paper as :func:`platoon_env.task.formation.paper_schedule` has it;
* ``extras`` — the optional dependency groups of ``pyproject.toml``;
* ``info`` — the record fields in ``info[agent]`` (:data:`platoon_env.task.record.INFO_FIELDS`)
  with their units and meanings, plus ``reward_terms`` and ``ended_by``.

To generate a table from another source, change the one function that builds it.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import re
import sys
import textwrap
import tokenize
from collections.abc import Callable
from pathlib import Path

from mkdocs.exceptions import PluginError

MARKER = re.compile(r"^<!-- generated: ([a-z_]+)(?: ([A-Za-z_]+))? -->$", re.MULTILINE)

_UNITS = (("_per_m2", "1/m²"), ("_mps2", "m/s²"), ("_mps", "m/s"), ("_radps", "rad/s"), ("_rad", "rad"),
          ("_m", "m"), ("_s", "s"))


def unit_of(name: str) -> str:
    """The unit a field name's suffix says (``-`` for none)."""
    return next((unit for suffix, unit in _UNITS if name.endswith(suffix)), "-")


def _number(value: float | None) -> str:
    if value is None:
        return "-"
    return f"{value:g}" if abs(value) < 1e6 else f"{value:.3g}"


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def observation_table() -> str:
    from platoon_env.config import ObservationConfig
    from platoon_env.task.observation import BoundContext, ObservationLayout

    layout = ObservationLayout.default(ObservationConfig(), BoundContext())
    include_scan = ObservationLayout.default(ObservationConfig(include_scan=True), BoundContext())
    scan = include_scan.terms[-1]
    note = (f"\n\n{layout.size} entries with the default `ObservationConfig`; with `include_scan=True` a last "
            f"term `{scan.name}` ({scan.meaning}). Bounds as in the default configuration (the gap bounds grow "
            "with the scenario's set-points: `env.observation_space(agent)` has the env's own).")
    return layout.markdown() + note


def action_table() -> str:
    from platoon_env.config import RobotSpec

    robot = RobotSpec()
    rows = [("0", "`a[0]`", f"linear speed `v = a[0] · {robot.max_speed_mps:g} m/s`", "`RobotSpec.max_speed_mps`"),
            ("1", "`a[1]`", f"yaw rate `ω = a[1] · {robot.max_yaw_rate_radps:g} rad/s`",
             "`RobotSpec.max_yaw_rate_radps`")]
    return _table(("index", "entry", "command", "scale"), rows)


def _field_comments(cls: type) -> dict[str, str]:
    """The ``# comment`` after each field of a dataclass, from its source."""
    comments: dict[str, str] = {}
    tokens = tokenize.generate_tokens(io.StringIO(inspect.getsource(cls)).readline)
    name, at_line_start = None, True
    for tok in tokens:
        if tok.type == tokenize.NAME and at_line_start:
            name = tok.string
        elif tok.type == tokenize.COMMENT and name is not None:
            comments[name] = tok.string.lstrip("# ")
        at_line_start = tok.type in (tokenize.NEWLINE, tokenize.NL, tokenize.INDENT, tokenize.DEDENT)
        if tok.type in (tokenize.NEWLINE, tokenize.NL):
            name = None
    return comments


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"`{value!r}`" if not dataclasses.is_dataclass(value) else f"`{type(value).__name__}()`"
    return _number(value)


def spec_table(name: str) -> str:
    import platoon_env.config as config

    cls = getattr(config, name, None)
    if cls is None or not dataclasses.is_dataclass(cls):
        raise PluginError(f"docs/hooks/tables.py: platoon_env.config has no dataclass {name!r}")
    comments = _field_comments(cls)
    rows = []
    for f in dataclasses.fields(cls):
        if f.name.startswith("_"):
            continue
        note = comments.get(f.name, "")
        bracket = re.match(r"\[([^\]]+)\]\s*(.*)", note)
        unit, note = (bracket.group(1), bracket.group(2)) if bracket else (unit_of(f.name), note)
        rows.append((f"`{f.name}`", _default(f), unit, note))
    return _table(("field", "default", "unit", "note"), rows)


def reward_table() -> str:
    from platoon_env.task.reward import rewards_table
    from platoon_env.task.termination import rules_table

    return (rewards_table() + "\n\nThe episode ends by these rules (`info[agent][\"ended_by\"]` names the one "
            "that fired):\n\n" + rules_table() + "\n\nThe weights:\n\n" + spec_table("RewardConfig"))


def info_table() -> str:
    from platoon_env.task.record import RECORD_FIELDS

    rows = [(f"`{f.name}`", "bool" if f.flag else "float", f.unit, f.meaning) for f in RECORD_FIELDS if f.info]
    rows += [("`reward_terms`", "dict", "-", "each reward term's weighted value this step, by name (they sum to "
                                               "the reward)"),
             ("`ended_by`", "str", "-", "the rule that ended the follower's episode at this step (\"\" while it "
                                        "runs)")]
    return _table(("key", "type", "unit", "meaning"), rows)


def record_table() -> str:
    from platoon_env.task.record import RECORD_FIELDS

    rows = [(f"`{f.name}`", f.unit, f.source, "yes" if f.info else "", f.meaning) for f in RECORD_FIELDS]
    return _table(("field", "unit", "source", "in info", "meaning"), rows)


def formation_table() -> str:
    from platoon_env.task.formation import PAPER_DURATION_S, paper_schedule

    phases = paper_schedule().phases
    ends = [p.start_s for p in phases[1:]] + [PAPER_DURATION_S]
    n = len(phases[0].d1_m)
    header = ("time [s]", *(f"follower_{k + 1} {what}" for k in range(n) for what in ("d1 [m]", "d2 [m]")))
    rows = [(f"{p.start_s:g}–{end:g}", *(_number(v) for k in range(n) for v in (p.d1_m[k], p.d2_m[k])))
            for p, end in zip(phases, ends)]
    return _table(header, rows)


def extras_table(root: Path) -> str:
    try:
        import tomllib
    except ImportError:  # Python 3.10 (the docs extra installs tomli there)
        import tomli as tomllib

    extras = tomllib.loads((root / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    rows = [(f"`{name}`", ", ".join(f"`{r}`" for r in reqs)) for name, reqs in extras.items()]
    return _table(("extra", "installs"), rows)


TABLES: dict[str, Callable[..., str]] = {"observation": observation_table, "action": action_table,
                                         "reward": reward_table, "info": info_table, "spec": spec_table,
                                         "record": record_table,
                                         "formation": formation_table,
                                         "extras": lambda: extras_table(_ROOT[0])}
_ROOT: list[Path] = [Path.cwd()]  # the folder of mkdocs.yml, set by on_config


def on_config(config, **kwargs):
    _ROOT[0] = Path(config.config_file_path).resolve().parent
    root = str(_ROOT[0])  # document the tree being built
    if root not in sys.path:
        sys.path.insert(0, root)
    return config


def on_page_markdown(markdown: str, page, config, files, **kwargs) -> str:
    def table(match: re.Match) -> str:
        name, argument = match.groups()
        if name not in TABLES:
            raise PluginError(f"{page.file.src_path}: no generated table {name!r} (known: {', '.join(TABLES)})")
        return TABLES[name](argument) if argument else TABLES[name]()

    return MARKER.sub(table, markdown)
