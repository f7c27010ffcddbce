"""Figures a paper would show: tracks on the map (Fig. 8), errors over time, an animation.

matplotlib and imageio are imported inside the functions (``render`` extra).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from platoon_env.analysis.episodes import EpisodeLog

__all__ = ["plot_tracks", "plot_errors", "write_animation", "TRACK_COLORS"]

#: leader red, follower_1 green, follower_2 blue, as in the paper's Fig. 8
TRACK_COLORS = ("#d62728", "#2ca02c", "#1f5fd6", "#ff7f0e", "#9467bd", "#17becf", "#8c564b", "#e377c2", "#7f7f7f")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_tracks(log: EpisodeLog, out_path: str | Path, grid: np.ndarray, extent: tuple[float, float, float, float],
                title: str = "", grid_is_probability: bool = True, grid_yaw_rad: float = 0.0) -> Path:
    """The map with the true tracks of every robot (solid) and the estimated ones (dashed).

    ``grid`` is an occupancy probability (or boolean occupancy) image with row 0 at the bottom and
    ``extent`` its ``(xmin, xmax, ymin, ymax)`` [m] in a frame rotated by ``grid_yaw_rad`` from the
    map frame (a SLAM map may be aligned with the walls it first saw).
    """
    plt = _plt()
    from matplotlib.transforms import Affine2D

    truth = log.true_poses[:, :, :2].reshape(-1, 2)
    lo = truth.min(axis=0) - 2.0
    hi = truth.max(axis=0) + 2.0
    img = np.asarray(grid, dtype=float)
    known = np.abs(img - 0.5) > 1e-3 if grid_is_probability else np.ones(img.shape, dtype=bool)
    if grid_yaw_rad == 0.0 and known.any():  # frame the mapped part of the grid, not its spare margin
        rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
        cx = (extent[1] - extent[0]) / img.shape[1]
        cy = (extent[3] - extent[2]) / img.shape[0]
        lo = np.minimum(lo, [extent[0] + cols[0] * cx, extent[2] + rows[0] * cy])
        hi = np.maximum(hi, [extent[0] + (cols[-1] + 1) * cx, extent[2] + (rows[-1] + 1) * cy])
    fig, ax = plt.subplots(figsize=(8, 8 * (hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-9) + 0.6))
    im = ax.imshow(1.0 - img if grid_is_probability else np.where(img > 0, 0.15, 1.0), cmap="gray", vmin=0,
                   vmax=1, origin="lower", extent=extent, interpolation="nearest")
    if grid_yaw_rad != 0.0:
        im.set_transform(Affine2D().rotate(grid_yaw_rad) + ax.transData)
    poses = log.true_poses
    ax.plot(poses[:, 0, 0], poses[:, 0, 1], color=TRACK_COLORS[0], lw=1.4, label="leader (true)")
    for k, agent in enumerate(log.agents):
        col = TRACK_COLORS[(k + 1) % len(TRACK_COLORS)]
        ax.plot(poses[:, k + 1, 0], poses[:, k + 1, 1], color=col, lw=1.2, label=f"{agent} (true)")
        est = log.est_poses[agent]
        ax.plot(est[:, 0], est[:, 1], color=col, lw=1.0, ls="--", label=f"{agent} (estimate)")
    if log.agents:
        lt = log.leader_tracks[log.agents[-1]]
        ax.plot(lt[:, 0], lt[:, 1], color=TRACK_COLORS[0], lw=1.0, ls="--",
                label=f"leader (estimate of {log.agents[-1]})")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    out = Path(out_path)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def plot_errors(log: EpisodeLog, out_path: str | Path, phase_starts_s: tuple[float, ...] = (),
                limits_m: tuple[float, float] | None = None, title: str = "") -> Path:
    """Tracking and gap errors of every follower against time, formation phases shaded."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    end = log.sim_time_s
    bounds = [0.0, *phase_starts_s, end]
    for ax in axes:
        for i in range(len(bounds) - 1):
            if i % 2:
                ax.axvspan(bounds[i], bounds[i + 1], color="0.92", lw=0)
        for c in phase_starts_s:
            ax.axvspan(c, min(c + 20.0, end), color="#fde0c5", lw=0, alpha=0.7)
    for k, agent in enumerate(log.agents):
        col = TRACK_COLORS[(k + 1) % len(TRACK_COLORS)]
        inf = log.infos[agent]
        axes[0].plot(inf["time_s"], inf["tracking_error_m"], color=col, lw=0.8, label=agent)
        axes[1].plot(inf["time_s"], inf["gap_error_m"], color=col, lw=0.8, label=agent)
    if limits_m is not None:
        axes[0].axhline(limits_m[0], color="k", ls=":", lw=0.8, label=f"paper max {limits_m[0]} m")
        axes[1].axhline(limits_m[1], color="k", ls=":", lw=0.8, label=f"paper max ±{limits_m[1]} m")
        axes[1].axhline(-limits_m[1], color="k", ls=":", lw=0.8)
    axes[0].set_ylabel("path-tracking error [m]")
    axes[1].set_ylabel("gap error l - d2 [m]")
    axes[1].set_xlabel("time [s]  (phases of the formation schedule alternately shaded; orange: 20 s after a change)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[0].set_title(title, fontsize=10)
    fig.tight_layout()
    out = Path(out_path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def write_animation(frames: list[np.ndarray], out_path: str | Path, fps: int = 12) -> Path:
    """Write ``frames`` (uint8 RGB) as a GIF (or an MP4 if ``out_path`` ends in .mp4 and ffmpeg exists)."""
    import imageio.v3 as iio

    if not frames:
        raise ValueError("write_animation needs at least one frame")
    out = Path(out_path)
    if out.suffix.lower() == ".gif":
        iio.imwrite(out, np.stack(frames), duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(out, np.stack(frames), fps=fps)
    return out
