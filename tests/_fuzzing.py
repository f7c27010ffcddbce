"""The configuration fuzz: random configurations through construct -> reset -> steps.

Each draw samples an :class:`EnvConfig`: every field of every nested spec is, with probability
``P_CHANGE``, drawn from the domain the spec declares (:func:`platoon_env.config._validate.domains`:
its ends, a uniform and a log-uniform draw, the default); fields without a declared domain (the
SLAM configuration's, its stages' included) are perturbed around their default; string choices are read from the
validator's own error message. The top-level fields (scenario, localisation, followers, periods)
are drawn from the modes and ranges of :class:`EnvConfig`. A draw that a check refuses must be
refused with a :class:`ConfigError` when the configuration or the env is built, and is counted;
one draw in ``P_INVALID`` also sets one field outside its domain, which must be refused the same way.
Every accepted draw builds an env (parallel or AEC), resets it, steps it a few times with the
paper's controller, random and extreme actions and a few refused actions, resets it again and
steps once; observations must stay finite and inside their space, rewards finite, true poses
finite. Any other outcome is a failure.

Run by ``tests/test_fuzz_configs.py`` in a child process with numba's bounds checking
(:func:`_boundscheck.run_checked`), all envs in one process one after the other (a kernel that
corrupts memory then kills a later env). ``python tests/_fuzzing.py N SEED`` runs it directly.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
import sys
import time
import traceback
from ast import literal_eval
from collections import Counter
from typing import Any

import numpy as np

from platoon_env.config import LOCALIZATION_MODES, ConfigError, EnvConfig, Kidnapping
from platoon_env.config._validate import Flag, Integer, Real, Windows, domains
from platoon_env.task.scenarios import BUILTIN_SCENARIOS as SCENARIOS

P_CHANGE = 0.2  # probability that a spec field is drawn (else its default)
SPEC_ATTEMPTS = 5  # draws of one spec before it keeps its defaults
UNDECLARED_DRAWN = 2.0  # fields drawn per draw of a spec that declares no domains (SlamConfig)
P_SECOND_EPISODE = 0.3  # a second reset (after the first episode) and one step
P_INVALID = 5  # one draw in this many also sets one field outside its domain
MAX_FOLLOWERS_DRAWN = 16
MAX_STEPS = 5  # steps of the first episode (max_cycles is drawn in 1..MAX_STEPS)
SUMMARY_PREFIX = "FUZZ-SUMMARY "

# the top-level fields of EnvConfig (its checks: periods in [1e-3, 10] s, the scan period a whole
# multiple of the control period and <= 60 s, 1..1000 physics sub-steps)
CONTROL_PERIODS_S = (1e-3, 0.05, 0.1, 0.25, 1.0, 10.0)
SUBSTEPS = (1, 2, 5, 20, 1000)

# nested specs of EnvConfig: field name -> spec class (the fields built by a default factory)
NESTED = {f.name: f.default_factory for f in dataclasses.fields(EnvConfig)
          if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory)}


# ---------------------------------------------------------------------- values from domains
def _real_edges(d: Real) -> tuple[float, float]:
    lo = float(np.nextafter(d.lo, d.hi)) if d.lo_open else float(d.lo)
    hi = float(np.nextafter(d.hi, d.lo)) if d.hi_open else float(d.hi)
    return lo, hi


def draw_real(d: Real, rng: np.random.Generator, default: float) -> tuple[float, str]:
    lo, hi = _real_edges(d)
    u = rng.random()
    if u < 0.15:
        return lo, "lo"
    if u < 0.3:
        return hi, "hi"
    if u < 0.45:
        return default, "default"
    if u < 0.7 or lo < 0 or hi <= 0:
        return float(rng.uniform(lo, hi)), "uniform"
    small = max(lo, hi * 1e-6)
    return float(min(hi, max(lo, math.exp(rng.uniform(math.log(small), math.log(hi)))))), "log"


def draw_integer(d: Integer, rng: np.random.Generator, default: int) -> tuple[int, str]:
    u = rng.random()
    if u < 0.15:
        return d.lo, "lo"
    if u < 0.3:
        return d.hi, "hi"
    if u < 0.45:
        return default, "default"
    if u < 0.7 or d.hi - d.lo < 10:
        return int(rng.integers(d.lo, d.hi, endpoint=True)), "uniform"
    lo = max(d.lo, 1)
    return int(min(d.hi, round(math.exp(rng.uniform(0.0, math.log(d.hi / lo))) * lo))), "log"


def draw_value(d, rng: np.random.Generator, default: Any) -> tuple[Any, str]:
    """A value inside domain ``d`` and which part of it (``lo``, ``hi``, ``default``, ...)."""
    if isinstance(d, Real):
        return draw_real(d, rng, default)
    if isinstance(d, Integer):
        return draw_integer(d, rng, default)
    if isinstance(d, Flag):
        return bool(rng.random() < 0.5), "flag"
    if isinstance(d, Windows):
        n = int(rng.integers(0, 4))
        pairs = tuple((draw_real(d.start, rng, 0.0)[0] if rng.random() < 0.3 else float(rng.uniform(0, 2)),
                       draw_real(d.duration, rng, 1.0)[0] if rng.random() < 0.3 else float(rng.uniform(0, 2)))
                      for _ in range(n))
        return pairs, f"{n} windows"
    raise TypeError(f"no sampler for domain {d!r}")


def invalid_value(d, rng: np.random.Generator) -> Any:
    """A value outside domain ``d`` (an end, a non-finite number, a wrong type)."""
    if isinstance(d, Real):
        span = max(abs(d.lo), abs(d.hi), 1.0)
        cands = [d.lo if d.lo_open else d.lo - 1e-6 * span, d.hi if d.hi_open else d.hi + 1e-6 * span,
                 math.nan, math.inf, -math.inf, "1", None, True, [0.5], 2**62 * span]
    elif isinstance(d, Integer):
        cands = [d.lo - 1, d.hi + 1, float(d.lo) + 0.5, True, str(d.lo), None, 2**70]
    elif isinstance(d, Flag):
        cands = [1, 0, "yes", None, np.float64(1.0)]
    else:
        cands = ["ab", ((1.0,),), ((-1.0, 1.0),), ((math.nan, 1.0),), ((0.0, 1.0),) * (d.max_count + 1), 5]
    return cands[int(rng.integers(len(cands)))]


# ---------------------------------------------------------------------- fields without a domain
@functools.cache
def string_choices(cls: type, name: str) -> tuple[str, ...]:
    """The choices a string field takes, read from its validator's message (empty if none says)."""
    try:
        cls(**{name: "\x00not-a-choice"})
    except ConfigError as exc:
        m = re.search(r"must be one of (\(.*?\))", str(exc))
        if m:
            try:
                return tuple(c for c in literal_eval(m.group(1)) if isinstance(c, str))
            except (ValueError, SyntaxError):
                return ()
    return ()


def perturb(default: Any, rng: np.random.Generator, choices: tuple[str, ...]) -> tuple[Any, str]:
    """A value near ``default`` for a field without a declared domain."""
    if isinstance(default, bool):
        return (not default), "flip"
    if isinstance(default, str):
        return (str(rng.choice(choices)), "choice") if choices else (default, "default")
    if isinstance(default, int):
        return int(max(0, [0, 1, default - 1, default + 1, 2 * default, default // 2][int(rng.integers(6))])), "near"
    if isinstance(default, float):
        return float(default * [0.0, 0.5, 0.9, 1.1, 2.0, 10.0][int(rng.integers(6))]), "near"
    return default, "default"


# ---------------------------------------------------------------------- configurations
@dataclasses.dataclass
class Draw:
    """One configuration draw: EnvConfig keywords, the fields drawn ('Spec.field' -> part of the
    domain) and the out-of-domain field (or None)."""

    kwargs: dict[str, Any]
    drawn: dict[str, str]
    invalid: str | None = None


@functools.cache
def _fields(cls: type) -> tuple[tuple[dataclasses.Field, ...], dict[str, Any], float, dict[str, type]]:
    """The fields of ``cls`` with a default, their domains, the chance to draw each and, for a spec
    that declares no domains, its nested dataclasses (SlamConfig's stages). The chance is
    ``P_CHANGE`` for declared domains, else about ``UNDECLARED_DRAWN`` fields per draw of the spec
    and its stages together."""
    dom = domains(cls)
    own = tuple(f for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING)
    stages = {} if dom else {f.name: f.default_factory for f in dataclasses.fields(cls)
                             if dataclasses.is_dataclass(f.default_factory)}
    n = len(own) + sum(len(_fields(stage)[0]) for stage in stages.values())
    p = P_CHANGE if dom else min(P_CHANGE, UNDECLARED_DRAWN / max(n, 1))
    return own, dom, p, stages


def draw_spec_fields(cls: type, rng: np.random.Generator, drawn: dict[str, str],
                     p_stage: float | None = None) -> dict[str, Any]:
    """Fields of ``cls`` drawn (a stage of an undeclared spec: each with its spec's chance ``p_stage``)."""
    own, dom, p, stages = _fields(cls)
    p = p if p_stage is None else p_stage
    out: dict[str, Any] = {}
    for f, u in zip(own, rng.random(len(own))):
        if u >= p:
            continue
        if f.name in dom:
            value, part = draw_value(dom[f.name], rng, f.default)
        else:
            value, part = perturb(f.default, rng, string_choices(cls, f.name) if isinstance(f.default, str) else ())
        out[f.name] = value
        drawn[f"{cls.__name__}.{f.name}"] = part
    for name, stage in stages.items():
        sub = draw_spec_fields(stage, rng, drawn, p)
        if sub:
            out[name] = stage(**sub)  # a ConfigError here is a refused draw of the spec (draw_spec)
    return out


def draw_spec(cls: type, rng: np.random.Generator, drawn: dict[str, str], rejected: Counter) -> dict[str, Any]:
    """Fields of ``cls`` drawn from their domains; a draw the spec refuses (its checks between its
    own fields) is counted in ``rejected`` and drawn again (at most ``SPEC_ATTEMPTS`` times)."""
    for _ in range(SPEC_ATTEMPTS):
        part: dict[str, str] = {}
        try:
            kw = draw_spec_fields(cls, rng, part)
            cls(**kw)
        except ConfigError as exc:
            rejected[_field_of(str(exc))] += 1
            continue
        drawn.update(part)
        return kw
    return {}


def draw_kidnappings(rng: np.random.Generator, n_followers: int, horizon_s: float,
                     drawn: dict[str, str]) -> tuple[Kidnapping, ...] | None:
    if rng.random() >= 0.25:
        return None
    dom = domains(Kidnapping)
    kids = []
    for _ in range(int(rng.integers(1, 3))):
        kw = {name: draw_value(d, rng, getattr(Kidnapping(time_s=0.0), name))[0] for name, d in dom.items()}
        if rng.random() < 0.7:  # most within the short episode, most on an existing robot
            kw["time_s"] = float(rng.uniform(0.0, horizon_s))
            kw["robot"] = int(rng.integers(0, n_followers + 2))
        kids.append(Kidnapping(**kw))
    drawn["Kidnapping"] = f"{len(kids)}"
    return tuple(kids)


def draw_top(rng: np.random.Generator, drawn: dict[str, str]) -> dict[str, Any]:
    names = list(SCENARIOS)  # "random" builds a map at every reset: drawn less often
    weights = np.array([0.5 if n == "random" else 1.0 for n in names])
    kw: dict[str, Any] = {"scenario": str(rng.choice(names, p=weights / weights.sum())),
                          "localization": str(rng.choice(LOCALIZATION_MODES, p=[0.35, 0.3, 0.35]))}
    if rng.random() < 0.8:  # up to MAX_FOLLOWERS_DRAWN (EnvConfig refuses what it does not allow)
        hi = MAX_FOLLOWERS_DRAWN if rng.random() < 0.3 else 4
        kw["n_followers"] = int(rng.integers(1, hi + 1))
    if rng.random() < 0.3:
        dt = float(rng.choice(CONTROL_PERIODS_S))
        ratio = int(rng.choice([1, 2, 3, 7])) if dt * 7 <= 60.0 else 1
        kw["control_period_s"], kw["scan_period_s"] = dt, dt * ratio
        drawn["EnvConfig.control_period_s"] = f"{dt} x {ratio}"
    if rng.random() < 0.2:
        kw["physics_substeps"] = int(rng.choice(SUBSTEPS))
        drawn["EnvConfig.physics_substeps"] = str(kw["physics_substeps"])
    kw["max_cycles"] = int(rng.integers(1, MAX_STEPS + 1))
    return kw


def draw_config(rng: np.random.Generator, invalid: bool, rejected: Counter) -> Draw:
    drawn: dict[str, str] = {}
    kw = draw_top(rng, drawn)
    specs = {name: draw_spec(cls, rng, drawn, rejected) for name, cls in NESTED.items()}
    if kw["localization"] != "slam":
        specs["slam"] = {}
    n = kw.get("n_followers", 2)
    kids = draw_kidnappings(rng, n, MAX_STEPS * kw.get("control_period_s", 0.1), drawn)
    bad = None
    if invalid:
        name = str(rng.choice([k for k in NESTED if domains(NESTED[k])]))
        dom = domains(NESTED[name])
        field = str(rng.choice(list(dom)))
        specs[name][field] = invalid_value(dom[field], rng)
        bad = f"{NESTED[name].__name__}.{field}={specs[name][field]!r}"
    # the specs are built here: an out-of-domain value must fail already in its own spec
    kwargs = dict(kw, **{name: ("spec", NESTED[name], v) for name, v in specs.items() if v})
    if kids is not None:
        kwargs["kidnappings"] = kids
    return Draw(kwargs, drawn, bad)


def build_config(draw: Draw) -> EnvConfig:
    kw = {k: (v[1](**v[2]) if isinstance(v, tuple) and len(v) == 3 and v[0] == "spec" else v)
          for k, v in draw.kwargs.items()}
    return EnvConfig(**kw)


def describe(draw: Draw) -> str:
    parts = []
    for k, v in draw.kwargs.items():
        if isinstance(v, tuple) and len(v) == 3 and v[0] == "spec":
            parts.append(f"{k}={v[1].__name__}({', '.join(f'{a}={b!r}' for a, b in v[2].items())})")
        else:
            parts.append(f"{k}={v!r}")
    return ", ".join(parts)


# ---------------------------------------------------------------------- running an env
class Failure(Exception):
    """An outcome the fuzz does not accept."""


BAD_ACTIONS = (np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.array([1 + 1j, 0.0]), np.array([True, False]),
               "ab", None, np.zeros(3), [[0.0, 0.0], [0.0, 0.0]])


def check_outputs(env, obs: dict, rewards: dict | None) -> None:
    """``env``: the parallel env (observation spaces and the true poses of its world)."""
    for agent, o in obs.items():
        space = env.observation_space(agent)
        if not (isinstance(o, np.ndarray) and o.dtype == np.float32 and np.all(np.isfinite(o)) and space.contains(o)):
            raise Failure(f"observation of {agent} not finite / outside its space: {np.asarray(o).tolist()}")
    for agent, r in (rewards or {}).items():
        if type(r) is not float or not math.isfinite(r):
            raise Failure(f"reward of {agent} is {r!r}")
    poses = env.world.poses
    if not np.all(np.isfinite(poses)):
        raise Failure(f"true poses not finite: {poses.tolist()}")


def pick_action(rng: np.random.Generator, paper, agent: str, o: np.ndarray):
    u = rng.random()
    if u < 0.5:
        return paper.act({agent: o})[agent]
    if u < 0.8:
        return rng.uniform(-1.5, 1.5, 2).astype(np.float32)
    return [np.array([1e300, -1e300]), [1, -1], np.array([0, 0], dtype=np.int64)][int(rng.integers(3))]


def expect_refused(step, rng: np.random.Generator) -> None:
    """``step(bad action)`` must raise ValueError (and change nothing: the caller steps on)."""
    bad = BAD_ACTIONS[int(rng.integers(len(BAD_ACTIONS)))]
    try:
        step(bad)
    except ValueError:
        return
    raise Failure(f"action {bad!r} was not refused")


def run_parallel(cfg: EnvConfig, rng: np.random.Generator) -> tuple[int, int]:
    import platoon_env
    from baselines import PaperController

    env = platoon_env.parallel_env(config=cfg)
    paper = PaperController.for_env(env)
    steps = 0
    episodes = 2 if rng.random() < P_SECOND_EPISODE else 1
    for episode, seed in enumerate(rng.integers(0, 2**31, episodes)):
        obs, _ = env.reset(seed=int(seed))
        paper.reset()
        check_outputs(env, obs, None)
        for _ in range(MAX_STEPS if episode == 0 else 1):
            if not env.agents:
                break
            if rng.random() < 0.1:
                agent = str(rng.choice(env.agents))
                expect_refused(lambda a, bad=agent: env.step({**{g: np.zeros(2) for g in env.agents}, bad: a}), rng)
            actions = {a: pick_action(rng, paper, a, obs[a]) for a in env.agents}
            obs, rewards, *_ = env.step(actions)
            check_outputs(env, obs, rewards)
            steps += 1
    env.close()
    return steps, env.n_followers


def run_aec(cfg: EnvConfig, rng: np.random.Generator) -> tuple[int, int]:
    import platoon_env
    from baselines import PaperController

    env = platoon_env.env(config=cfg)
    par = env.env.env  # OrderEnforcing <- parallel_to_aec_wrapper <- the parallel env
    paper = PaperController.for_env(env)
    env.reset(seed=int(rng.integers(0, 2**31)))
    steps = 0
    for agent in env.agent_iter(max_iter=3 * env.num_agents * MAX_STEPS):
        obs, reward, term, trunc, _ = env.last()
        check_outputs(par, {agent: obs}, {agent: float(reward)})
        if term or trunc:
            env.step(None)
            continue
        if rng.random() < 0.15:
            expect_refused(env.step, rng)
        env.step(pick_action(rng, paper, agent, obs))
        steps += 1
    env.close()
    return steps, par.n_followers


# ---------------------------------------------------------------------- the fuzz
@dataclasses.dataclass
class Tally:
    draws: int = 0
    valid: int = 0
    steps: int = 0
    rejected: Counter = dataclasses.field(default_factory=Counter)  # in-domain draws refused, by field
    invalid_refused: int = 0
    failures: list = dataclasses.field(default_factory=list)
    covered: Counter = dataclasses.field(default_factory=Counter)  # 'Spec.field:part' in accepted draws
    kinds: Counter = dataclasses.field(default_factory=Counter)  # localisation / scenario / followers / api

    def summary(self, seconds: float) -> dict[str, Any]:
        return {"draws": self.draws, "valid": self.valid, "steps": self.steps,
                "rejected": sum(self.rejected.values()), "rejected_by": dict(self.rejected.most_common()),
                "invalid_refused": self.invalid_refused, "failures": self.failures,
                "covered": dict(self.covered), "kinds": dict(self.kinds), "seconds": round(seconds, 1)}


def _field_of(msg: str) -> str:
    m = re.match(r"\s*([A-Za-z]+\.[A-Za-z_0-9]+)", msg)
    return m.group(1) if m else msg[:40]


def fuzz_one(index: int, seed: int, tally: Tally) -> None:
    rng = np.random.default_rng([seed, index])
    draw = draw_config(rng, rng.integers(P_INVALID) == 0, tally.rejected)
    print(f"D {index}: {describe(draw)}"[:800], flush=True)
    tally.draws += 1
    phase = "construct"
    try:
        cfg = build_config(draw)
        api = "aec" if rng.random() < 0.2 else "parallel"
        try:
            phase = "build the env"
            steps, n_followers = (run_aec if api == "aec" else run_parallel)(cfg, rng)
        except ConfigError as exc:
            if draw.invalid is not None:
                raise Failure(f"out-of-domain {draw.invalid} refused only when the env was built: {exc}") from None
            tally.rejected[_field_of(str(exc))] += 1
            return
        phase = "run"
    except ConfigError as exc:
        if draw.invalid is not None:
            tally.invalid_refused += 1
        else:
            tally.rejected[_field_of(str(exc))] += 1
        return
    except BaseException as exc:  # noqa: BLE001 - every other outcome is what the fuzz looks for
        if isinstance(exc, KeyboardInterrupt):
            raise
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        tally.failures.append({"draw": index, "phase": phase, "config": describe(draw)[:2000],
                               "error": f"{type(exc).__name__}: {str(exc)[:500]}",
                               "at": f"{frame.filename}:{frame.lineno}"})
        return
    if draw.invalid is not None:
        tally.failures.append({"draw": index, "phase": "construct", "config": describe(draw)[:2000],
                               "error": f"out-of-domain {draw.invalid} was accepted", "at": ""})
        return
    tally.valid += 1
    tally.steps += steps
    tally.covered.update(f"{k}:{v}" for k, v in draw.drawn.items())
    tally.kinds.update([cfg.localization, cfg.scenario, f"followers={n_followers}", api])


def main(n_valid: int, seed: int, max_draws: int) -> dict[str, Any]:
    """Draw configurations until ``n_valid`` ran (or ``max_draws`` were drawn); print and return
    the summary."""
    t0 = time.perf_counter()
    tally = Tally()
    index = 0
    while tally.valid < n_valid and index < max_draws:
        fuzz_one(index, seed, tally)
        index += 1
    summary = tally.summary(time.perf_counter() - t0)
    print(SUMMARY_PREFIX + json.dumps(summary), flush=True)
    return summary


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 10 * int(sys.argv[1]))
