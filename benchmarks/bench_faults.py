"""The paper's controller under faults: collisions and errors per fault and level.

For every cell (a fault at one level) the paper scenario (722 s, lab loop, Table 1) runs with the
paper's SLAM and the baseline controller on ``--seeds`` seeds, stepped together by the batched
simulator. Everything else is the default configuration (2 % actuation noise on), so ``none`` is
the default realism level. Reported per cell, over all followers of all seeds: collisions,
steady-state max and RMS of the tracking error (true, from the leader's true track with the offset)
and of the gap error, own-pose RMS and max, the longest time without a leader pose (leader age) and
the smallest time to collision seen by the followers' own lasers.

Targets (exit status 1 if missed): no collision in any cell up to 90 % loss, 30 s outages,
40-scan latency, 30 % beam dropout, a 90 deg dead sector, 4 people; at the default level (``none``)
steady-state maxima within the paper's 0.24 m tracking / 0.16 m gap. The levels at which the
maxima stop holding are reported (the ``paper`` column).

    python benchmarks/bench_faults.py [--seeds 0 1 2 3 4 5] [--only loss latency ...] [--out runs/faults]
        [--max-cycles N]  (shorter episodes for a quick look)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from platoon_env.analysis.episodes import follower_summary, platoon_summary, run_batch
from platoon_env.config import CommsSpec, EnvConfig, LaserFaults, MotionNoise, PeopleSpec

PAPER_TRACKING_M = 0.24
PAPER_GAP_M = 0.16
OUTAGE_START_S = 100.0  # [s] when the outages of the outage cells begin

# (fault, level label, numeric level for the figure, config overrides, must not collide)
CELLS: list[tuple[str, str, float, dict, bool]] = [("none", "default", 0.0, {}, True)]
CELLS += [("loss", f"{p:.0%}", p, {"comms": CommsSpec(loss_probability=p)}, p <= 0.9)
          for p in (0.3, 0.6, 0.9, 0.99)]
CELLS += [("bursty loss", "bursts of 5 scans, 20 %", 0.2,
           {"comms": CommsSpec(p_good_to_bad=0.05, p_bad_to_good=0.2)}, True)]
CELLS += [("outage", f"{d:.0f} s", d, {"comms": CommsSpec(outages=((OUTAGE_START_S, d),))}, d <= 30)
          for d in (5.0, 15.0, 30.0)]
CELLS += [("latency", f"{n} scans", float(n), {"comms": CommsSpec(latency_scans=n)}, n <= 40) for n in (1, 10, 20, 40)]
CELLS += [("beam dropout", f"{p:.0%}", p, {"laser_faults": LaserFaults(dropout_probability=p)}, p <= 0.3)
          for p in (0.1, 0.3, 0.5)]
CELLS += [("dead sector", f"{w:.0f} deg ahead", w,
           {"laser_faults": LaserFaults(dead_sector_width_rad=math.radians(w))}, w <= 90) for w in (45.0, 90.0)]
CELLS += [("actuation noise", f"{s:.0%}", s, {"motion": MotionNoise(wheel_speed_noise=s)}, False)
          for s in (0.0, 0.05, 0.1)]
CELLS += [("wheel slip", f"{r:g} /s", r, {"motion": MotionNoise(slip_rate_per_s=r)}, False) for r in (0.05, 0.2)]
CELLS += [("people", f"{n}", float(n), {"people": PeopleSpec(count=n)}, n <= 4) for n in (2, 4, 10)]
CELLS += [("followers", f"{n}", float(n), {"n_followers": n}, True) for n in (4, 8)]


def run_cell(overrides: dict, seeds: list[int], max_cycles: int | None) -> dict:
    cfg = EnvConfig(scenario="paper", localization="slam", max_cycles=max_cycles, **overrides)
    t0 = time.perf_counter()
    logs = run_batch(cfg, seeds)
    wall = time.perf_counter() - t0
    rows = [follower_summary(log, a) for log in logs for a in log.agents]
    plat = [platoon_summary(log) for log in logs]

    def agg(key: str, part: str, stat: str) -> float:
        vals = [r[key][part][stat] for r in rows]
        vals = [v for v in vals if np.isfinite(v)]
        if not vals:
            return float("nan")
        return float(max(vals)) if stat == "max" else float(np.sqrt(np.mean(np.square(vals))))

    pose_rms = [r["pose_error_m"]["rms"] for r in rows]
    return {
        "collisions": int(sum(r["collided"] for r in rows)),
        "follower_episodes": len(rows),
        "tracking_max_m": agg("tracking_error_m", "steady_state", "max"),
        "tracking_rms_m": agg("tracking_error_m", "steady_state", "rms"),
        "gap_max_m": agg("gap_error_m", "steady_state", "max"),
        "gap_rms_m": agg("gap_error_m", "steady_state", "rms"),
        "pose_rms_worst_m": float(max(pose_rms)),
        "pose_max_m": float(max(r["pose_error_m"]["max"] for r in rows)),
        "max_leader_age_s": float(max(r["max_leader_age_s"] for r in rows)),
        "min_ttc_s": float(min(r["min_time_to_collision_s"] for r in rows)),
        "string_gap_rms_ratio_worst": float(np.nanmax([p["string_stability"]["worst_gap_rms_ratio"] for p in plat]))
        if any(np.isfinite(p["string_stability"]["worst_gap_rms_ratio"]) for p in plat) else float("nan"),
        "wall_s": wall,
    }


def table(results: list[dict]) -> str:
    head = ("| fault | level | collisions | tracking max / RMS [m] | gap max / RMS [m] | own pose RMS worst / max [m] "
            "| longest leader age [s] | min TTC [s] | within the paper |")
    lines = [head, "|" + "---|" * 9]
    for r in results:
        m = r["metrics"]
        ok = m["tracking_max_m"] <= PAPER_TRACKING_M and m["gap_max_m"] <= PAPER_GAP_M
        lines.append(f"| {r['fault']} | {r['level']} | {m['collisions']}/{m['follower_episodes']} | "
                     f"{m['tracking_max_m']:.3f} / {m['tracking_rms_m']:.3f} | "
                     f"{m['gap_max_m']:.3f} / {m['gap_rms_m']:.3f}"
                     f" | {m['pose_rms_worst_m']:.3f} / {m['pose_max_m']:.2f} | {m['max_leader_age_s']:.1f} | "
                     f"{m['min_ttc_s']:.1f} | {'yes' if ok else 'no'} |")
    return "\n".join(lines)


def figure(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    faults = [f for f in dict.fromkeys(r["fault"] for r in results) if f != "none"]
    base = next(r for r in results if r["fault"] == "none")
    cols = 4
    rows = math.ceil(len(faults) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, fault in zip(axes.ravel(), faults):
        cells = [r for r in results if r["fault"] == fault]
        x = [r["value"] for r in cells]
        labels = [r["level"] for r in cells]
        for key, lab, col in (("tracking_max_m", "tracking max", "tab:blue"), ("gap_max_m", "gap max", "tab:orange")):
            ax.plot(x, [r["metrics"][key] for r in cells], "o-", color=col, label=lab)
            ax.axhline(base["metrics"][key], color=col, lw=0.7, ls=":")
        ax.axhline(PAPER_TRACKING_M, color="tab:blue", lw=0.8, ls="--")
        ax.axhline(PAPER_GAP_M, color="tab:orange", lw=0.8, ls="--")
        for xi, r in zip(x, cells):
            if r["metrics"]["collisions"]:
                ax.annotate(f"{r['metrics']['collisions']} coll.", (xi, r["metrics"]["tracking_max_m"]), color="red",
                            fontsize=7)
        ax.set_xticks(x)
        ax.set_xticklabels(labels, fontsize=7, rotation=20)
        ax.set_yscale("log")
        ax.set_title(fault, fontsize=9)
        ax.set_ylabel("steady-state max [m]", fontsize=8)
    for ax in axes.ravel()[len(faults):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Paper scenario, SLAM, baseline: steady-state max errors vs fault level (dashed: the paper's 0.24 / "
                 "0.16 m; dotted: no fault)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--only", nargs="+", default=None, help="faults to run (names as in the table)")
    ap.add_argument("--max-cycles", type=int, default=None)
    ap.add_argument("--out", default="runs/faults", help="folder for faults.json, faults.md, faults.png")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    collisions_ok = True
    for fault, level, value, overrides, must_not_collide in CELLS:
        if args.only and fault not in args.only and fault != "none":
            continue
        m = run_cell(overrides, args.seeds, args.max_cycles)
        results.append({"fault": fault, "level": level, "value": value, "metrics": m,
                        "must_not_collide": must_not_collide})
        bad = must_not_collide and m["collisions"] > 0
        collisions_ok &= not bad
        print(f"{fault:16s} {level:26s} collisions {m['collisions']:2d}/{m['follower_episodes']:<3d} tracking max "
              f"{m['tracking_max_m']:.3f} gap max {m['gap_max_m']:.3f} pose rms {m['pose_rms_worst_m']:.3f} "
              f"({m['wall_s']:.0f} s){'  <- FAIL' if bad else ''}", flush=True)
    base = results[0]["metrics"]
    paper_ok = base["tracking_max_m"] <= PAPER_TRACKING_M and base["gap_max_m"] <= PAPER_GAP_M
    ok = paper_ok and collisions_ok
    print(f"default level within the paper's maxima: {'PASS' if paper_ok else 'FAIL'}; "
          f"no collision where required: {'PASS' if collisions_ok else 'FAIL'}")
    (out / "faults.json").write_text(json.dumps({"seeds": args.seeds, "max_cycles": args.max_cycles,
                                                 "cells": results}, indent=2))
    (out / "faults.md").write_text(table(results) + "\n")
    if len(results) > 1:
        figure(results, out / "faults.png")
    print(f"wrote {out / 'faults.json'}, {out / 'faults.md'}" + (f", {out / 'faults.png'}" if len(results) > 1 else ""))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
