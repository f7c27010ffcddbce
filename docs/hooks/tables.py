"""MkDocs hook: the environment's tables, generated from the code at build time.

A page asks for a table with a marker line ``<!-- generated: NAME -->``; NAME is a key of
:data:`TABLES`. Each table reads the code that defines it, so the pages cannot drift from it:

* ``observation`` — :mod:`platoon_env.task.observation` (names, units, bounds, meanings);
* ``action`` — :class:`platoon_env.task.observation.ActionScaler` on the default robot;
* ``reward`` — :class:`platoon_env.config.RewardConfig`: its formula and ``spec RewardConfig``;
* ``spec NAME`` — the fields of the dataclass ``platoon_env.config.NAME``: default, unit (the
  comment's ``[unit]``, else the name's suffix) and the comment written beside the field;
* ``formation`` — Table 1 of the paper as :func:`platoon_env.task.formation.paper_schedule` has it;
* ``extras`` — the optional dependency groups of ``pyproject.toml``;
* ``info`` — :data:`platoon_env.core.INFO_FIELDS`, described by :data:`INFO_MEANINGS` below: a key
  of one without the other fails the build.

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

#: what each key of ``info[agent]`` means (units are read off the key's suffix)
INFO_MEANINGS = {
    "time_s": "simulated time of the step",
    "tracking_error_m": "`|y - d1|`: distance of the true pose from the set-point offset along the leader's true track",
    "lateral_offset_m": "true signed offset `y` from the leader's true track (positive = left)",
    "gap_error_m": "true `l - d2`: gap along the leader's true track minus the set-point (signed)",
    "gap_m": "true gap `l` along the leader's track",
    "pose_error_m": "own position estimate vs truth (0 with ground truth)",
    "heading_error_rad": "own heading estimate vs truth",
    "leader_pose_error_m": "newest leader-track pose vs the leader's true pose at that scan",
    "leader_visible": "the follower's latest scan has a beam on the leader's body",
    "collided": "the follower touched a wall, a robot or a pedestrian",
    "d1_m": "formation offset set-point `d1`",
    "d2_m": "formation gap set-point `d2`",
    "new_scan": "a scan period ended in this step (new scans, broadcast and SLAM update)",
    "path_tracking_error_m": "the paper's path-tracking error: the true pose's lateral distance from the "
                             "follower's own target path",
    "pose_uncertainty_m": "1-sigma position uncertainty of the own estimate (0 with ground truth, a "
                          "dead-reckoning bound with odometry, the SLAM's own figure with SLAM)",
    "leader_pose_uncertainty_m": "the same for the newest leader estimate",
    "leader_age_s": "age of the newest leader pose on the follower's track",
    "path_remaining_m": "known target path ahead of the follower's projection",
    "forward_clearance_m": "free distance straight ahead on the own latest scan, less what was driven since",
    "time_to_collision_s": "forward clearance / own speed (999 when not closing in)",
}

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
    from platoon_env.task.observation import ObservationLayout

    layout = ObservationLayout(ObservationConfig())
    low, high = layout.bounds()
    rows = [(str(i), f"`{name}`", unit, _number(float(low[i])), _number(float(high[i])), meaning)
            for i, (name, _lo, _hi, unit, meaning) in enumerate(layout.fields)]
    look = layout.lookahead_slice
    cfg = layout.config
    rows.append((f"{look.start}–{look.stop - 1}", "lookahead x, y", "m", _number(float(low[look.start])),
                 _number(float(high[look.start])),
                 f"{cfg.lookahead_points} target-path points every {cfg.lookahead_spacing_m:g} m ahead, in the "
                 f"follower's frame, x then y per point (`ObservationConfig.lookahead_points`, "
                 f"`lookahead_spacing_m`)"))
    rows.append((f"{look.stop}–", "scan (optional)", "-", "0", "1",
                 f"`ObservationConfig(include_scan=True)`: the own scan as {cfg.scan_sectors} sector minima "
                 f"divided by the laser's range"))
    note = (f"\n\n{layout.size} entries with the default `ObservationConfig`. Bounds as in the default "
            "configuration (the gap bounds grow with the scenario's set-points: "
            "`env.observation_space(agent)` has the env's own).")
    return _table(("index", "name", "unit", "low", "high", "meaning"), rows) + note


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
    from platoon_env.config import RewardConfig

    doc = inspect.cleandoc(RewardConfig.__doc__ or "")
    if "::" not in doc:
        raise PluginError("docs/hooks/tables.py: RewardConfig's docstring has no formula block (``::``)")
    rest = doc.split("::", 1)[1]
    block = []
    for line in rest.strip("\n").split("\n"):
        if line.strip() and not line.startswith(" "):
            break
        block.append(line)
    formula = textwrap.dedent("\n".join(block)).strip("\n")
    return f"```text\n{formula}\n```\n\n" + spec_table("RewardConfig")


def info_table() -> str:
    from platoon_env.core import BOOL_INFO_FIELDS, INFO_FIELDS

    missing = [k for k in INFO_FIELDS if k not in INFO_MEANINGS]
    stale = [k for k in INFO_MEANINGS if k not in INFO_FIELDS]
    if missing or stale:
        raise PluginError(f"docs/hooks/tables.py: INFO_MEANINGS lacks {missing} and describes unknown {stale}")
    rows = [(f"`{k}`", "bool" if k in BOOL_INFO_FIELDS else "float", unit_of(k) if k not in BOOL_INFO_FIELDS else "-",
             INFO_MEANINGS[k]) for k in INFO_FIELDS]
    return _table(("key", "type", "unit", "meaning"), rows)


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
