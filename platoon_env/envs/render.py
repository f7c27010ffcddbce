"""Rendering: ``rgb_array`` frames (Pillow) and a ``human`` window (matplotlib).

Imported only when an env is created with a ``render_mode`` (or by the plotting commands), so the
core package needs neither Pillow nor matplotlib (both are in the ``render`` extra).
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from PIL import Image, ImageDraw
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    raise ImportError("rendering needs Pillow: pip install 'platoon_env[render]'") from exc

__all__ = ["Renderer", "ROBOT_COLORS"]

#: leader red, follower_1 green, follower_2 blue (as in the paper's Fig. 8), then more
ROBOT_COLORS: tuple[tuple[int, int, int], ...] = (
    (220, 30, 30), (30, 160, 50), (40, 80, 220), (230, 140, 0), (150, 60, 190), (0, 170, 170),
    (120, 120, 0), (200, 80, 140), (90, 90, 90))
_MAX_FRAME_PX = 900


class Renderer:
    """Draws the map, the robots, their latest laser returns, the leader's true track and every
    follower's current target path."""

    def __init__(self, env: Any, max_size_px: int = _MAX_FRAME_PX) -> None:
        self.env = env
        m = env.world.map
        h, w = m.shape
        self.scale = min(1.0, max_size_px / max(h, w))  # pixels per cell
        self.size = (max(int(round(w * self.scale)), 1), max(int(round(h * self.scale)), 1))
        grey = np.where(m.blocked, 40, 245).astype(np.uint8)[::-1]  # row 0 is the bottom
        self._background = Image.fromarray(grey).resize(self.size, Image.Resampling.NEAREST).convert("RGB")
        self._map = m
        self._fig = None
        self._im = None

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Map-frame points ``(..., 2)`` [m] to pixel coordinates."""
        ox, oy = self._map.origin_xy_m
        k = self.scale / self._map.resolution_m
        xy = np.asarray(xy, dtype=float)
        return np.stack([(xy[..., 0] - ox) * k, self.size[1] - (xy[..., 1] - oy) * k], axis=-1)

    def frame(self) -> np.ndarray:
        """The current frame as an ``(H, W, 3)`` uint8 array."""
        env = self.env
        world = env.world
        img = self._background.copy()
        draw = ImageDraw.Draw(img)
        k_m = self.scale / self._map.resolution_m  # pixels per metre
        # laser returns of every robot
        scan = world.last_scan
        if scan is not None:
            for r in range(world.n_robots):
                pose = scan.poses[r]
                ranges = scan.ranges_m[r]
                ok = ranges < world.laser.max_range_m
                a = pose[2] + world.beam_angles_rad[ok]
                sx = pose[0] + world.laser.mount_x_m * np.cos(pose[2])
                sy = pose[1] + world.laser.mount_x_m * np.sin(pose[2])
                pts = self.to_px(np.column_stack([sx + ranges[ok] * np.cos(a), sy + ranges[ok] * np.sin(a)]))
                col = tuple(int(0.8 * c + 0.2 * 255) for c in ROBOT_COLORS[r % len(ROBOT_COLORS)])
                draw.point([tuple(p) for p in pts], fill=col)
        # leader's true track and the followers' target paths
        track = env.true_leader_track.xy
        if track.shape[0] > 1:
            draw.line([tuple(p) for p in self.to_px(track[::5])], fill=(240, 150, 150), width=1)
        for k, agent in enumerate(env.possible_agents):
            nav = env.navigators.get(agent)
            if nav is not None and nav.target_path is not None:
                p = nav.target_path
                col = ROBOT_COLORS[(k + 1) % len(ROBOT_COLORS)]
                draw.line([tuple(q) for q in self.to_px(np.column_stack([p.x, p.y]))[::2]], fill=col, width=1)
        # pedestrians
        core = getattr(env, "core", None)
        if core is not None:
            for x, y, rad in core.faults.people[0]:
                if np.isfinite(x):
                    c = self.to_px(np.array([x, y]))
                    rp = rad * k_m
                    draw.ellipse([c[0] - rp, c[1] - rp, c[0] + rp, c[1] + rp], outline=(90, 60, 0), fill=(230, 180, 60))
        # robots: footprint disc and heading
        for r in range(world.n_robots):
            x, y, th = world.poses[r]
            c = self.to_px(np.array([x, y]))
            rad = world.radii_m[r] * k_m
            col = ROBOT_COLORS[r % len(ROBOT_COLORS)]
            draw.ellipse([c[0] - rad, c[1] - rad, c[0] + rad, c[1] + rad], outline=(0, 0, 0), fill=col)
            tip = self.to_px(np.array([x + world.radii_m[r] * np.cos(th), y + world.radii_m[r] * np.sin(th)]))
            draw.line([tuple(c), tuple(tip)], fill=(0, 0, 0), width=2)
        draw.text((6, 4), f"t = {env.time_s:7.1f} s   {env.config.localization}", fill=(0, 0, 0))
        return np.asarray(img, dtype=np.uint8)

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame`` in a matplotlib window (``render_mode="human"``)."""
        import matplotlib.pyplot as plt

        if self._fig is None:
            plt.ion()
            self._fig, ax = plt.subplots(figsize=(frame.shape[1] / 100, frame.shape[0] / 100))
            ax.set_axis_off()
            self._im = ax.imshow(frame)
            self._fig.tight_layout()
        else:
            self._im.set_data(frame)
        self._fig.canvas.draw_idle()
        plt.pause(1.0 / self.env.metadata["render_fps"])

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
