"""The one drawing of a run: arena, obstacles, robots, targets and trajectories, as a PNG.

`draw_episode` draws a complete episode (every pose known); `hnrn render` draws the episode it
runs with it and `hnrn replay --render` a recorded one. `draw_tracks` is the plain drawing for
a recording that lacks poses or its scenario: whatever tracks it holds, over the arena.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

WALL_COLOUR = "#2b2b2b"
FLOOR_COLOUR = "#f7f7f4"
OBSTACLE_COLOUR = "#8d8d8d"
COLLISION_COLOUR = "#d62728"


def robot_colours(n: int) -> list:
    """Distinct colours, leaving out the reds (collisions are marked red) and greys (obstacles)."""
    import matplotlib

    if n <= 16:
        small = n <= 8
        cmap = matplotlib.colormaps["tab10" if small else "tab20"]
        keep = [i for i in range(10 if small else 20) if i not in ((3, 7) if small else (6, 7, 14, 15))]
        return [cmap(keep[i]) for i in range(n)]
    cmap = matplotlib.colormaps["turbo"]
    return [cmap(0.08 + 0.74 * i / (n - 1)) for i in range(n)]  # stop before turbo's reds


def _heading(ax, x, y, yaw, r, colour, lw=1.2, zorder=6):
    ax.plot([x, x + r * math.cos(yaw)], [y, y + r * math.sin(yaw)], color=colour, lw=lw, solid_capstyle="round", zorder=zorder)


def draw_episode(scenario, poses: np.ndarray | None, out_path, title: str | None = None, subtitle: str | None = None,
                 arrived: np.ndarray | None = None, collided: np.ndarray | None = None, goal_tolerance_m: float = 0.3,
                 scan: tuple[int, np.ndarray] | None = None, range_max_m: float = 3.5, dpi: int = 150) -> Path:
    """Draw one episode of `scenario` to a PNG and return its path.

    poses: (T, N, 3) x, y, yaw per step (T >= 1; row 0 the start) or None for the layout only
    (starts, targets and the straight lines between them). arrived / collided: (N,) bool flags
    of the final state (collisions get a red cross); when omitted they are not marked.
    scan: (robot index, ranges (B,)) draws that robot's laser from its last pose: beams that hit
    something as rays ending in a dot, free beams (reading range_max_m) faintly.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon, Rectangle

    from hnrn_core import geometry

    n = scenario.n_robots
    h = scenario.arena_half_m
    colours = robot_colours(n)
    if poses is not None:
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (n, 3) or poses.shape[0] < 1:
            raise ValueError(f"poses must have shape (T, {n}, 3), got {poses.shape}")

    fig, ax = plt.subplots(figsize=(7.2, 7.6 if subtitle else 7.2), dpi=dpi)
    ax.set_facecolor("white")
    ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, facecolor=FLOOR_COLOUR, edgecolor="none", zorder=0))
    for v in np.arange(-math.floor(h), math.floor(h) + 1):
        ax.axvline(v, color="#e2e2dc", lw=0.6, zorder=0.5)
        ax.axhline(v, color="#e2e2dc", lw=0.6, zorder=0.5)
    ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, fill=False, edgecolor=WALL_COLOUR, lw=4, zorder=7))

    obs = scenario.obstacles
    for cx, cy, r in obs.circles:
        ax.add_patch(Circle((cx, cy), r, facecolor=OBSTACLE_COLOUR, edgecolor="#555555", lw=1, zorder=2))
    for corners in geometry.box_corners(obs.boxes):
        ax.add_patch(Polygon(corners, closed=True, facecolor=OBSTACLE_COLOUR, edgecolor="#555555", lw=1, zorder=2))

    starts = scenario.starts if poses is None else poses[0, :, :2]
    start_yaw = scenario.yaws if poses is None else poses[0, :, 2]
    label_ids = n <= 16
    for i in range(n):
        c, r = colours[i], scenario.radii[i]
        gx, gy = scenario.goals[i]
        ax.add_patch(Circle((gx, gy), goal_tolerance_m, fill=False, edgecolor=c, lw=0.8, ls=(0, (2, 2)), alpha=0.8, zorder=3))
        ax.plot(gx, gy, marker="*", ms=9, color=c, mec="#333333", mew=0.5, zorder=8)
        sx, sy = starts[i]
        ax.add_patch(Circle((sx, sy), r, fill=False, edgecolor=c, lw=1.3, zorder=4))
        _heading(ax, sx, sy, start_yaw[i], r, c, lw=1.0, zorder=4)
        if poses is None:
            ax.plot([sx, gx], [sy, gy], color=c, lw=1.0, ls=(0, (4, 3)), alpha=0.6, zorder=3)
        else:
            ax.plot(poses[:, i, 0], poses[:, i, 1], color=c, lw=1.7, alpha=0.9, solid_capstyle="round", zorder=5)
            fx, fy, fyaw = poses[-1, i]
            hit = collided is not None and bool(collided[i])
            ax.add_patch(Circle((fx, fy), r, facecolor=c, edgecolor=COLLISION_COLOUR if hit else "#222222",
                                lw=1.8 if hit else 0.8, alpha=0.95, zorder=6))
            _heading(ax, fx, fy, fyaw, r, "white", lw=1.4, zorder=6.5)
            if hit:
                ax.plot(fx, fy, marker="x", ms=9, mew=2.2, color=COLLISION_COLOUR, zorder=9)
        if label_ids:
            ax.annotate(str(i), (sx, sy), xytext=(0, r * 72 * 7.2 / (2 * h + 0.8) + 3), textcoords="offset points",
                        ha="center", va="bottom", fontsize=7, color="#333333", zorder=9)

    if scan is not None:
        i, ranges = scan
        ranges = np.asarray(ranges, dtype=np.float64)
        px, py, pyaw = (poses[-1, i] if poses is not None else (*scenario.starts[i], scenario.yaws[i]))
        ang = pyaw + 2 * math.pi * np.arange(ranges.shape[0]) / ranges.shape[0]
        ex, ey = px + ranges * np.cos(ang), py + ranges * np.sin(ang)
        hit = ranges < range_max_m
        for m, alpha, lw in ((~hit, 0.10, 0.4), (hit, 0.35, 0.5)):
            xs = np.stack([np.full(m.sum(), px), ex[m], np.full(m.sum(), np.nan)], axis=1).ravel()
            ys = np.stack([np.full(m.sum(), py), ey[m], np.full(m.sum(), np.nan)], axis=1).ravel()
            ax.plot(xs, ys, color="#212529", lw=lw, alpha=alpha, zorder=4.5)
        ax.plot(ex[hit], ey[hit], ls="none", marker="o", ms=1.6, color="#212529", zorder=8.5)

    pad = 0.4
    ax.set_xlim(-h - pad, h + pad)
    ax.set_ylim(-h - pad, h + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.tick_params(labelsize=8)
    for s in ax.spines.values():
        s.set_visible(False)
    if title:
        ax.set_title(title, fontsize=12, pad=22 if subtitle else 8, fontweight="bold")
    if subtitle:
        ax.text(0.5, 1.012, subtitle, transform=ax.transAxes, ha="center", va="bottom", fontsize=8.5, color="#444444")

    handles = [
        Line2D([], [], marker="o", ls="none", mfc="none", mec="#444444", ms=8, label="start"),
        Line2D([], [], marker="*", ls="none", color="#999999", mec="#333333", ms=10, label="target (0.3 m)"),
    ]
    if poses is not None:
        handles += [Line2D([], [], color="#666666", lw=1.7, label="trajectory"),
                    Line2D([], [], marker="o", ls="none", color="#666666", mec="#222222", ms=8, label="final pose")]
        if collided is not None and np.any(collided):
            handles.append(Line2D([], [], marker="x", ls="none", color=COLLISION_COLOUR, mew=2.2, ms=8, label="collision"))
    if scan is not None:
        handles.append(Line2D([], [], color="#212529", lw=1, marker="o", ms=3, label=f"laser of robot {scan[0]}"))
    if obs.circles.shape[0] or obs.boxes.shape[0]:
        handles.append(Rectangle((0, 0), 1, 1, facecolor=OBSTACLE_COLOUR, edgecolor="#555555", label="obstacle"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.075), ncol=len(handles), fontsize=8,
              frameon=False, handletextpad=0.3, columnspacing=1.2)
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, facecolor="white")
    plt.close(fig)
    return out


def draw_tracks(out_path, poses: np.ndarray, title: str, scenario=None, finals: list | None = None,
                arena_half_m: float = 6.0) -> Path:
    """Draw partial tracks: poses (T, N, 3) with NaN where a robot's pose was not recorded;
    finals[i] the robot's last recorded state (radius_m, status, goal_x, goal_y) or None."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon, Rectangle

    from hnrn_core.geometry import box_corners

    fig, ax = plt.subplots(figsize=(7, 7))
    h = scenario.arena_half_m if scenario is not None else arena_half_m
    ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, fill=False, lw=2, color="k"))
    if scenario is not None:
        for cx, cy, r in scenario.obstacles.circles:
            ax.add_patch(Circle((cx, cy), r, color="0.5"))
        if len(scenario.obstacles.boxes):
            for corners in box_corners(scenario.obstacles.boxes):
                ax.add_patch(Polygon(corners, color="0.5"))
    cmap = plt.get_cmap("hsv")
    n = poses.shape[1]
    for i in range(n):
        c = cmap(i / max(n, 1))
        p = poses[:, i]
        p = p[~np.isnan(p[:, 0])]
        if not len(p):
            continue
        ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=1.2)
        final = finals[i] if finals is not None else None
        radius = final.radius_m if final else 0.225
        status = final.status if final else 0
        ax.add_patch(Circle((p[-1, 0], p[-1, 1]), radius, fill=status != 2, color=c, alpha=0.6))
        ax.plot(p[0, 0], p[0, 1], "o", color=c, ms=3)
        if final is not None:
            ax.plot(final.goal_x, final.goal_y, "x", color=c, ms=6)
    ax.set_title(title)
    ax.set_xlim(-h - 0.3, h + 0.3)
    ax.set_ylim(-h - 0.3, h + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return Path(out_path)
