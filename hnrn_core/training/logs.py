"""Training logs: a CSV of curves, its PNG, and the weights MANIFEST (command line, seed, hashes)."""

from __future__ import annotations

import csv
import hashlib
import json
import shlex
import sys
import time
from pathlib import Path

LOG_COLUMNS = ["update", "wall_s", "actor_loss", "critic_loss", "reward", "eval_success_rate", "eval_robot_success_rate"]


class CsvLog:
    """Appends rows (resumable: an existing file is continued, not overwritten)."""

    def __init__(self, path, columns: list[str] = LOG_COLUMNS, resume: bool = False):
        self.path = Path(path)
        self.columns = list(columns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not (resume and self.path.exists()):
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(self.columns)

    def write(self, **row) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([_fmt(row.get(c, "")) for c in self.columns])


def _fmt(v):
    return f"{v:.6g}" if isinstance(v, float) else v


def read_csv(path) -> dict[str, list[float]]:
    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    cols: dict[str, list[float]] = {}
    for r in rows:
        for k, v in r.items():
            cols.setdefault(k, []).append(float(v) if v not in ("", None) else float("nan"))
    return cols


def plot_curves(csv_path, png_path, title: str = "") -> None:
    """Actor loss, critic loss, reward and evaluation success rate against wall time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    c = read_csv(csv_path)
    if not c.get("wall_s"):
        return
    t = np.array(c["wall_s"]) / 60.0
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for ax, key in zip(axes.flat, ["actor_loss", "critic_loss", "reward", "eval_success_rate"]):
        y = np.array(c.get(key, [np.nan] * len(t)))
        ok = np.isfinite(y)
        ax.plot(t[ok], y[ok], marker="o" if key == "eval_success_rate" else None, ms=3)
        ax.set_title(key)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("wall time (min)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


def sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def command_line() -> str:
    argv = list(sys.argv)
    if argv and argv[0].endswith("hnrn"):
        argv[0] = "hnrn"
    return shlex.join(argv)


def record_manifest(weights_dir, files: list[str], seed: int, wall_s: float, extra: dict | None = None,
                    command: str | None = None) -> None:
    """Add/replace entries of weights_dir/MANIFEST.json for `files` (names inside weights_dir)."""
    d = Path(weights_dir)
    path = d / "MANIFEST.json"
    manifest = json.loads(path.read_text()) if path.exists() else {}
    for name in files:
        manifest[name] = {
            "command": command or command_line(),
            "seed": seed,
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "wall_s": round(float(wall_s), 1),
            "sha256": sha256(d / name),
            "bytes": (d / name).stat().st_size,
            **(extra or {}),
        }
    path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
