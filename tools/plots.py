"""`hnrn plots fig4` (also `python -m tools.plots fig4`): the paper's Fig 4 from training logs.

Two panels against DDPG updates (or wall time): actor loss (top) and success rate of 20 robots
on random-20 (bottom), one line per regime (hybrid, two-stage, collision-only). Prints, as JSON,
for each regime and curve the update at which it reaches its plateau: the first logged point
after which the smoothed curve stays within `--tol` x (its range) of its final value (mean of
the last 20 % of points); null when the curve has not settled by the end of the log (its last
20 % still spans more than the band) or never moved (e.g. a success rate that stays 0).
Scale-free, since the regimes' rewards (so actor losses) differ in scale.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

COLORS = {"hybrid": "tab:red", "two-stage": "tab:green", "collision-only": "tab:blue"}
OTHER_COLORS = ("tab:orange", "tab:purple", "tab:brown", "tab:gray")
"""Further logs (e.g. the shipped recipe's run) in these, in the order given."""


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over finite points (window in points)."""
    out = np.empty_like(y)
    for i in range(len(y)):
        out[i] = np.mean(y[max(0, i - window + 1):i + 1])
    return out


def plateau_index(y: np.ndarray, tol: float) -> int:
    """First index after which y stays within tol * (max - min) of its final value; -1 when the
    curve has not settled (its last 20 % still spans more than that band) or never moved."""
    if len(y) < 2:
        return -1
    tail = max(2, int(math.ceil(0.2 * len(y))))
    final = float(np.mean(y[-tail:]))
    band = tol * float(np.max(y) - np.min(y))
    if band == 0.0 or float(np.ptp(y[-tail:])) > band:
        return -1
    outside = np.flatnonzero(np.abs(y - final) > band)
    return 0 if outside.size == 0 else min(int(outside[-1]) + 1, len(y) - 1)


def load_log(path) -> dict[str, np.ndarray]:
    from hnrn_core.training.logs import read_csv

    cols = read_csv(path)
    missing = [c for c in ("update", "wall_s", "actor_loss", "eval_success_rate") if c not in cols]
    if missing:
        from hnrn_core.errors import UserError

        raise UserError(f"{path} lacks columns {missing}: is it a `hnrn train ...` log (train.csv / log.csv)?")
    return {k: np.asarray(v, dtype=float) for k, v in cols.items()}


def stage_switch(path) -> int | None:
    """Update at which a two-stage run entered its second stage (regime.json next to the log)."""
    meta = Path(path).parent / "regime.json"
    if meta.exists():
        s = int(json.loads(meta.read_text()).get("stage1_updates", 0))
        return s or None
    return None


def fig4(logs: dict[str, str], out, x: str = "update", window: int = 5, tol: float = 0.1, title: str | None = None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    summary = {}
    for name, path in logs.items():
        d = load_log(path)
        xs = d[x]
        color = COLORS.get(name) or OTHER_COLORS[sum(1 for k in list(logs)[:list(logs).index(name)] if k not in COLORS) % len(OTHER_COLORS)]
        ok = np.isfinite(d["actor_loss"])
        loss = smooth(d["actor_loss"][ok], window)
        top.plot(xs[ok], d["actor_loss"][ok], color=color, alpha=0.25, lw=0.8)
        top.plot(xs[ok], loss, color=color, label=name)
        ev = np.isfinite(d["eval_success_rate"])
        succ = d["eval_success_rate"][ev]
        bottom.plot(xs[ev], succ, color=color, marker="o", ms=3, label=f"{name}: episodes (all 20 arrive)")
        robots = d.get("eval_robot_success_rate")
        if robots is None or not np.isfinite(robots).any():
            robots = d.get("eval_robot_success")  # the e2e-rl (PPO) log's name for it
        if robots is not None and np.isfinite(robots[ev]).any():
            bottom.plot(xs[ev], robots[ev], color=color, ls=":", marker=".", ms=3, label=f"{name}: robots arrived")
        switch = stage_switch(path)
        if switch is not None and x == "update":
            for ax in (top, bottom):
                ax.axvline(switch, color=color, ls="--", lw=0.8)
        li = plateau_index(loss, tol)
        si = plateau_index(smooth(succ, 2), tol) if succ.size else -1
        summary[name] = {
            "log": str(path), "updates": float(np.nanmax(d["update"])), "wall_s": float(np.nanmax(d["wall_s"])),
            "actor_loss_plateau_" + x: float(xs[ok][li]) if li >= 0 else None,
            "success_plateau_" + x: float(xs[ev][si]) if si >= 0 else None,
            "success_final": float(np.mean(succ[-max(1, int(math.ceil(0.2 * succ.size))):])) if succ.size else None,
            "success_max": float(succ.max()) if succ.size else None,
            "robot_success_final": (float(np.nanmean(robots[ev][-max(1, int(math.ceil(0.2 * succ.size))):]))
                                    if robots is not None and succ.size and np.isfinite(robots[ev]).any() else None),
            "stage_switch_update": switch,
        }
    top.set_ylabel("actor loss (-Q), smoothed")
    top.set_title(title or "Actor loss and success rate with 20 robots (random-20)", fontsize=10)
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    bottom.set_ylabel("success rate, 20 robots\n(solid: episodes, dotted: robots)")
    bottom.set_xlabel({"update": "DDPG updates", "wall_s": "wall time (s)"}.get(x, x))
    bottom.set_ylim(-0.05, 1.05)
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return {"out": str(out), "x": x, "tol": tol, "regimes": summary}


def _parse_logs(items: list[str]) -> dict[str, str]:
    from hnrn_core.errors import UserError

    logs = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise UserError(f"--logs entries are NAME=PATH (e.g. hybrid=runs/fig4/hybrid/train.csv), got {item!r}")
        if not Path(path).exists():
            raise UserError(f"log {path} not found: run the `hnrn train ddpg --regime {name}` command first")
        logs[name] = path
    return logs


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="figure", metavar="FIGURE")
    f4 = sub.add_parser("fig4", help="actor loss and success rate with 20 robots over training, per regime",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    f4.add_argument("--logs", nargs="+", required=True, metavar="NAME=CSV",
                    help="one per regime, e.g. collision-only=runs/fig4/collision-only/train.csv")
    f4.add_argument("--out", default="docs/fig4.png", help="PNG to write (default: %(default)s)")
    f4.add_argument("--x", choices=["update", "wall_s"], default="update", help="x axis (default: %(default)s)")
    f4.add_argument("--window", type=int, default=5, help="points in the actor-loss moving average (default: %(default)s)")
    f4.add_argument("--tol", type=float, default=0.1, help="plateau band as a fraction of a curve's range (default: %(default)s)")
    f4.add_argument("--title", default=None, help="figure title")


def run(args) -> int:
    from hnrn_core.errors import UserError

    if getattr(args, "figure", None) != "fig4":
        raise UserError("say which figure: hnrn plots fig4 --logs NAME=CSV ... (see --help)")
    print(json.dumps(fig4(_parse_logs(args.logs), args.out, args.x, args.window, args.tol, args.title), indent=2))
    return 0


if __name__ == "__main__":  # `python -m tools.plots` is the same as `hnrn plots ...`
    from tools.cli import main

    sys.exit(main(['plots', *sys.argv[1:]]))
