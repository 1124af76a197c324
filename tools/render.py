"""`hnrn render`: a picture of an episode: arena, obstacles, robots, targets and trajectories.

`draw_episode(scenario, poses, out_path, title=...)` is the reusable part: other commands call
it for their trajectory PNGs (evaluation, replay, training reports). The command itself runs
one episode of a method (default: the target controller) and draws it.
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


def add_arguments(p) -> None:
    p.add_argument("--scenario", default="circle-8", help="scenario name, e.g. random-20, obstacles-8 (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="scenario and policy seed (default: %(default)s)")
    p.add_argument("--out", default="run.png", help="PNG to write (default: %(default)s)")
    p.add_argument("--method", default="target", help="method from the registry driving the robots (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=None, help="step cap (default: 60 s = 600 steps)")
    p.add_argument("--layout-only", action="store_true", help="draw starts and targets without running an episode")
    p.add_argument("--show-scan", type=int, default=None, metavar="ROBOT",
                   help="also draw this robot's laser scan at its last pose")


def run(args) -> int:
    from hnrn_core.errors import UserError
    from hnrn_core.policies.registry import make_policy
    from hnrn_core.rollout import run_episode
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.world import World

    if not str(args.out).lower().endswith(".png"):
        raise UserError(f"--out must name a .png file, got {args.out!r}")
    sc = make_scenario(args.scenario, args.seed)
    if args.show_scan is not None and not 0 <= args.show_scan < sc.n_robots:
        raise UserError(f"--show-scan must be a robot index 0..{sc.n_robots - 1}, got {args.show_scan}")
    title = f"{sc.name}  seed {args.seed}"
    if args.layout_only:
        scan = None
        if args.show_scan is not None:
            scan = (args.show_scan, World(sc).scans()[args.show_scan])
        out = draw_episode(sc, None, args.out, title=title, subtitle="layout: starts, targets, straight lines", scan=scan)
    else:
        policy = make_policy(args.method)
        res = run_episode(World(sc), policy, seed=args.seed, max_steps=args.max_steps, record=True)
        poses, _ = res.trajectory.arrays()
        m, st = res.metrics, res.world.state
        when = f"all arrived in {m.time_spent_s:.1f} s" if m.success else f"{int(st.arrived.sum())}/{sc.n_robots} arrived"
        path = f", mean path {m.path_length_m:.2f} m" if st.arrived.any() else ""
        subtitle = f"method {args.method}: {when}, collisions {int(st.collided.sum())}, {m.steps} steps{path}"
        scan = None if args.show_scan is None else (args.show_scan, res.world.scans()[args.show_scan])
        out = draw_episode(sc, poses, args.out, title=title, subtitle=subtitle, arrived=st.arrived, collided=st.collided,
                           goal_tolerance_m=res.world.config.goal_tolerance_m, scan=scan,
                           range_max_m=res.world.config.lidar.range_max_m)
    print(out)
    return 0
