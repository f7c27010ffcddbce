"""Cost of the follower path update: the compiled smoothing fit against FITPACK through scipy.

Records the path updates of a batch of ``--worlds`` paper-scenario worlds x 2 followers (ground
truth, random actions) and replays them, medians over ``--repeats``:

- per path: the fit of each recorded knot set by ``platoon_env.control.smoothing.parcur`` (called
  from Python, and in a compiled loop over all paths: the cost inside the batched kernel) and by
  ``scipy.interpolate._fitpack._parcur`` (the FITPACK call the navigator made per path before,
  same arguments);
- per update: ``PathBatch.update`` of all followers of the batch (serial and parallel builds), wall
  time and process CPU time (the latter is steadier on a machine shared with other work).

    python benchmarks/bench_spline.py [--worlds 64] [--steps 200] [--repeats 7]

Run with another tree on ``PYTHONPATH`` the script times that tree's ``PathBatch.update`` (the
per-path part needs ``platoon_env.control.smoothing`` and is skipped without it).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import numpy as np

from platoon_env.config import EnvConfig
from platoon_env.control.navigator import PathBatch
from platoon_env.core import BatchSim


def record_updates(worlds: int, steps: int, seed: int) -> tuple[EnvConfig, list[tuple]]:
    """The arguments of every path update of ``steps`` steps of a batch (copies)."""
    cfg = EnvConfig(scenario="paper", localization="ground_truth")
    core = BatchSim(cfg, worlds)
    core.reset(seeds=list(range(seed, seed + worlds)))
    calls: list[tuple] = []
    update = core.paths.update

    def recording(*args):
        calls.append(copy.deepcopy(args))
        update(*args)

    core.paths.update = recording
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        core.step(rng.uniform(-0.2, 1.0, (worlds, core.n_followers, 2)))
    return cfg, calls


def replay(cfg: EnvConfig, calls: list[tuple], parallel: bool, on_update=None) -> tuple[float, float]:
    """Wall and process CPU seconds to replay the recorded updates on a fresh batch
    (``on_update(batch, process)`` after each)."""
    e_n, f_n = calls[0][1].shape
    batch = PathBatch(e_n, f_n, cfg.path, cfg.observation)
    wall = cpu = 0.0
    for args in calls:
        t0, c0 = time.perf_counter(), time.process_time()
        batch.update(parallel, *args[1:])
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if on_update is not None:
            on_update(batch, args[1])
    return wall, cpu


def knot_sets(cfg: EnvConfig, calls: list[tuple]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every knot set (points, chord) of 3 knots or more fitted during the recorded updates."""
    sets = []

    def grab(batch, process):
        for e, f, p in np.argwhere((batch._counts >= 3) & process[:, :, None]):
            m = int(batch._counts[e, f, p])
            sets.append((batch._knots[e, f, p, :m].copy(), batch._chord[e, f, p, :m].copy()))

    replay(cfg, calls, False, grab)
    return sets


def per_path(cfg: EnvConfig, sets, repeats: int) -> None:
    from numba import njit
    from scipy.interpolate import _fitpack

    from platoon_env.control.smoothing import parcur

    var = cfg.path.smoothing_std_m ** 2
    m_max = max(xy.shape[0] for xy, _ in sets)
    nest_max = m_max + 6
    t = np.empty(nest_max)
    c = np.empty((nest_max, 2))
    ones = np.ones(m_max)
    packed_xy = np.concatenate([xy for xy, _ in sets])
    packed_u = np.concatenate([u for _, u in sets])
    starts = np.cumsum([0] + [xy.shape[0] for xy, _ in sets])

    @njit(nogil=True)
    def fit_all(xy, u, starts, ones, var, t, c):
        for i in range(starts.shape[0] - 1):
            a, b = starts[i], starts[i + 1]
            m = b - a
            k = min(3, m - 1)
            parcur(xy[a:b], u[a:b], ones[:m], m * var, k, max(m + 2 * k, 2 * k + 3), t, c)

    def compiled_from_python():
        for xy, u in sets:
            m = xy.shape[0]
            k = min(3, m - 1)
            parcur(xy, u, ones[:m], m * var, k, max(m + 2 * k, 2 * k + 3), t, c)

    def scipy_fitpack():
        for xy, u in sets:
            m = xy.shape[0]
            k = min(3, m - 1)
            _fitpack._parcur(np.ravel(xy), ones[:m], u, float(u[0]), float(u[-1]), k, 0, 1, m * var, np.zeros(0),
                             max(m + 2 * k, 2 * k + 3), np.zeros(0), np.zeros(0, dtype=np.int32), 0)

    fit_all(packed_xy, packed_u, starts, ones, var, t, c)
    compiled_from_python()
    res: dict[str, list[float]] = {"compiled loop": [], "compiled, from Python": [], "scipy FITPACK": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit_all(packed_xy, packed_u, starts, ones, var, t, c)
        res["compiled loop"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        compiled_from_python()
        res["compiled, from Python"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        scipy_fitpack()
        res["scipy FITPACK"].append(time.perf_counter() - t0)
    ms = [xy.shape[0] for xy, _ in sets]
    print(f"per path: {len(sets)} knot sets, {min(ms)}..{max(ms)} knots (median {int(np.median(ms))}),"
          f" medians of {repeats}:")
    for name, v in res.items():
        print(f"  {name:24s} {1e6 * statistics.median(v) / len(sets):7.2f} us/path")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=64)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg, calls = record_updates(args.worlds, args.steps, args.seed)
    pairs = sum(int(np.count_nonzero(a[1])) for a in calls)
    print(f"{len(calls)} path updates recorded ({args.worlds} worlds x 2 followers, {pairs} follower updates)")
    for parallel in (False, True):
        replay(cfg, calls[:3], parallel)  # compile / load
    res = {False: [], True: []}
    for _ in range(args.repeats):
        for parallel in (False, True):
            res[parallel].append(replay(cfg, calls, parallel))
    for parallel in (False, True):
        wall = statistics.median(w for w, _ in res[parallel])
        cpu = statistics.median(c for _, c in res[parallel])
        build = "parallel" if parallel else "serial  "
        print(f"PathBatch.update, {build}: wall {1e6 * wall / len(calls):8.1f} us/update"
              f" ({1e6 * wall / pairs:5.2f} us per follower), process CPU {1e6 * cpu / len(calls):8.1f} us/update")
    try:
        per_path(cfg, knot_sets(cfg, calls), args.repeats)
    except ImportError:
        print("per path: skipped (no platoon_env.control.smoothing in this tree)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
