"""`hnrn evaluate --table`: the paper's Table 2 (or the beyond-paper scenarios) in one command.

Every (method, scenario) pair is one task for `tools.evaluate.evaluate_method` on the same
seeds S..S+E-1; tasks run on a spawn-context process pool (largest first) with a progress bar.
Outputs: `<out-dir>/<name>.csv` (one row per method x scenario, every aggregate column),
`<out-dir>/<name>.md` (the paper's layout, mean/std per cell, + time ratio against ORCA),
`--json` prints {"rows": [...]} on stdout, `--doc FILE` rewrites the generated block of FILE.
"""

from __future__ import annotations

import csv
import json
import math
import multiprocessing as mp
import os
import signal
import sys
import time
from pathlib import Path

PAPER_METHODS = ("orca-paper", "orca-tuned", "supervised", "e2e-rl", "two-stage", "hnrn")
LEARNED = ("hnrn", "hnrn-paper", "ddpg", "supervised", "e2e-rl", "two-stage")
PAPER_SCENARIOS = ("circle-2", "circle-4", "circle-8", "circle-16", "random-20", "random-32")
BEYOND_SCENARIOS = ("obstacles-8", "obstacles-16", "hetero-8", "hetero-16", "doorway-8", "doorway-16")

CELLS = (("success_rate", "Success rate"), ("collision_rate", "Collision rate"), ("timeout_rate", "Timeout rate"),
         ("time_spent_s", "Time spent (s)"), ("path_length_m", "Trajectory length (m)"),
         ("extra_time_s", "Extra time per robot (s)"), ("mean_speed_mps", "Average speed (m/s)"),
         ("extra_distance_m", "Extra distance per robot (m)"))
ROW_KEYS = ("method", "scenario", "n_robots", "episodes", "seed", "status", "success_rate", "success_rate_std",
            "collision_rate", "collision_rate_std", "timeout_rate", "timeout_rate_std", "robot_success_rate",
            "robot_success_rate_std", "time_spent_s", "time_spent_s_std", "path_length_m", "path_length_m_std",
            "extra_time_s", "extra_time_s_std", "mean_speed_mps", "mean_speed_mps_std", "extra_distance_m",
            "extra_distance_m_std", "recovery_share", "approach_share", "guard_share", "wall_s", "cpu_s", "error")

# The paper's Table 2 (mean), by N = 2, 4, 8, 16, 20, 32; None where the paper has no row.
PAPER_TABLE2 = {
    "success_rate": {"ORCA": (1.000, 1.000, 0.982, 0.971, 0.850, 0.724),
                     "Supervised": (1.000, 0.951, 0.882, 0.722, 0.512, 0.190),
                     "RL (Long)": (1.000, 1.000, 1.000, 1.000, 0.867, 0.817),
                     "HNRN": (1.000, 1.000, 1.000, 1.000, 0.941, 0.842)},
    "collision_rate": {"ORCA": (0.000, 0.000, 0.000, 0.000, 0.041, 0.133),
                       "Supervised": (0.000, 0.021, 0.102, 0.332, 0.332, 0.490),
                       "RL (Long)": (0.000, 0.000, 0.000, 0.000, 0.023, 0.143),
                       "HNRN": (0.000, 0.000, 0.000, 0.000, 0.036, 0.110)},
    "time_spent_s": {"ORCA": (2.419, 5.435, 8.354, 15.357, 20.132, 31.592),
                     "Supervised": (3.232, 6.642, 13.731, 26.238, 32.346, 43.310),
                     "RL (Long)": (2.123, 4.145, 6.919, 10.312, 16.145, 25.490),
                     "HNRN": (2.087, 4.731, 6.242, 11.248, 14.467, 20.421)},
    "path_length_m": {"ORCA": (5.231, 8.562, 15.978, 26.562, 37.134, 47.294),
                      "Supervised": (6.125, 11.396, 17.432, 33.432, 40.031, 57.445),
                      "RL (Long)": (5.037, 6.332, 9.379, 15.334, 20.332, 30.198),
                      "HNRN": (5.128, 7.242, 8.931, 12.837, 16.332, 25.460)},
}
PAPER_N = (2, 4, 8, 16, 20, 32)


def add_table_arguments(p) -> None:
    """Options of `hnrn evaluate --table` (the shared ones, --episodes --seed --json, are evaluate's)."""
    g = p.add_argument_group("--table options")
    g.add_argument("--methods", default=None, help=f"comma-separated methods (default: {','.join(PAPER_METHODS)})")
    g.add_argument("--scenarios", default=None, help=f"comma-separated scenarios (default: {','.join(PAPER_SCENARIOS)})")
    g.add_argument("--beyond", action="store_true", help=f"the beyond-paper scenarios instead: {','.join(BEYOND_SCENARIOS)}")
    g.add_argument("--out-dir", default="runs/table", help="where the CSV and Markdown go (default: %(default)s)")
    g.add_argument("--name", default=None, help="file stem of the outputs (default: table2, or beyond with --beyond)")
    g.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    g.add_argument("--allow-missing", action="store_true", help="report methods without weights as missing instead of failing")
    g.add_argument("--merge", action="store_true",
                   help="keep the cells of other methods from an existing <out-dir>/<name>.csv of the same episodes and seed "
                        "(re-run only the methods whose weights changed)")
    g.add_argument("--doc", default=None, help="also rewrite the generated block <!-- table:NAME --> of this Markdown file")
    g.add_argument("--headline", default=None,
                   help="also rewrite the block <!-- table:headline --> of this Markdown file (README.md): hnrn against "
                        "orca-tuned and the paper, per scenario")


def _task(job: tuple) -> dict:
    """One (method, scenario) cell, in a worker process."""
    method, scenario, episodes, seed, max_steps, options = job
    from hnrn_core.errors import UserError
    from tools.evaluate import evaluate_method

    t, cpu = time.time(), time.process_time()
    try:
        res = evaluate_method(method, scenario, episodes, seed, max_steps=max_steps, **options)
        res["status"] = "ok"
    except UserError as exc:
        res = {"method": method, "scenario": scenario, "status": "error", "error": str(exc)}
    res["wall_s"] = round(time.time() - t, 2)
    res["cpu_s"] = round(time.process_time() - cpu, 2)  # this worker's CPU time: the cost on an idle machine
    return res


def _cost(job: tuple) -> float:
    """Rough work estimate (robots x steps) to start the largest tasks first."""
    from hnrn_core.scenarios import parse_name

    _, n = parse_name(job[1])
    slow = {"hnrn": 2.0, "e2e-rl": 2.0, "two-stage": 1.5, "supervised": 1.5}.get(job[0], 1.0)
    return n * (1 + n / 8) * slow


def method_options(method: str, options: dict) -> dict:
    """The options a method's factory takes: weights for the learned ones, lambda mode for HNRN."""
    keep = {"weights_dir"} if method in LEARNED else set()
    if method in ("hnrn", "hnrn-paper"):
        keep |= {"lambda_mode", "fixed_lambda"}
    return {k: v for k, v in options.items() if k in keep and v is not None}


def check_methods(methods: list[str], options: dict, allow_missing: bool) -> dict[str, str]:
    """Load each method once here, so that a missing weights file is one clear line, not a
    traceback from a worker. Returns {method: reason} for the missing ones (allow_missing)."""
    from hnrn_core.errors import UserError
    from hnrn_core.policies.registry import make_policy

    missing = {}
    for m in methods:
        try:
            make_policy(m, **method_options(m, options))
        except UserError as exc:
            if not allow_missing:
                raise UserError(f"method {m}: {exc} (or pass --allow-missing to report it as missing)") from None
            missing[m] = str(exc)
    return missing


def weights_digest(weights_dir: str | None) -> dict[str, str]:
    """sha256 (first 12 hex digits) of every .npz in the weights directory: which weights made a cell."""
    import hashlib

    d = Path(weights_dir) if weights_dir else Path(__file__).resolve().parent.parent / "hnrn_core" / "weights"
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest()[:12] for f in sorted(d.glob("*.npz"))}


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_sweep(methods: list[str], scenarios: list[str], episodes: int, seed: int, workers: int,
              max_steps: int | None = None, options: dict | None = None, missing: dict | None = None,
              progress: bool = True) -> list[dict]:
    from tqdm import tqdm

    options = {k: v for k, v in (options or {}).items() if v is not None}
    missing = missing or {}
    jobs = [(m, s, episodes, seed, max_steps, method_options(m, options)) for m in methods if m not in missing for s in scenarios]
    jobs.sort(key=_cost, reverse=True)
    rows = [{"method": m, "scenario": s, "status": "missing", "error": missing[m]} for m in missing for s in scenarios]
    bar = tqdm(total=len(jobs), desc=f"table ({episodes} episodes/cell)", unit="cell", disable=not progress, file=sys.stderr)
    if workers <= 1:
        for job in jobs:
            rows.append(_task(job))
            bar.update(1)
    else:
        # SIGTERM unwinds like Ctrl-C, so that the pool's __exit__ terminates the workers
        # (killed without unwinding, the parent would leave them running their cells).
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            with mp.get_context("spawn").Pool(workers) as pool:
                for res in pool.imap_unordered(_task, jobs):
                    rows.append(res)
                    bar.update(1)
                    bar.set_postfix_str(f"{res['method']} {res['scenario']}")
        finally:
            signal.signal(signal.SIGTERM, previous)
    bar.close()
    order = {(m, s): i for i, (m, s) in enumerate((m, s) for m in methods for s in scenarios)}
    rows.sort(key=lambda r: order[(r["method"], r["scenario"])])
    for r in rows:
        r.setdefault("episodes", episodes)
        r.setdefault("seed", seed)
    return rows


def _num(v) -> float:
    return float("nan") if v is None or v == "" else float(v)


def _cell(row: dict, key: str) -> str:
    if row.get("status") != "ok":
        return row.get("status", "missing")
    mean, std = _num(row.get(key)), _num(row.get(key + "_std"))
    if math.isnan(mean):
        return "n/a (no success)" if key == "time_spent_s" else "n/a"
    return f"{mean:.3f}/{std:.3f}"


def markdown_table(rows: list[dict], methods: list[str], scenarios: list[str]) -> str:
    """The paper's Table 2 layout: one block per metric, a row per method, a column per scenario."""
    by = {(r["method"], r["scenario"]): r for r in rows}
    lines = ["| Metric | Method | " + " | ".join(scenarios) + " |", "|---|---|" + "---|" * len(scenarios)]
    for key, label in CELLS:
        for i, m in enumerate(methods):
            cells = [_cell(by.get((m, s), {}), key) for s in scenarios]
            lines.append(f"| {label if i == 0 else ''} | {m} | " + " | ".join(cells) + " |")
    ratio_ref = [m for m in ("orca-paper", "orca-tuned") if m in methods]
    for ref in ratio_ref:
        lines.append(f"| Time / {ref} time | (ratio of means) | " + " | ".join("" for _ in scenarios) + " |")
        for m in methods:
            cells = []
            for s in scenarios:
                a, b = by.get((m, s), {}), by.get((ref, s), {})
                ta, tb = _num(a.get("time_spent_s")), _num(b.get("time_spent_s"))
                cells.append("n/a" if math.isnan(ta) or math.isnan(tb) or tb == 0 else f"{ta / tb:.3f}")
            lines.append(f"| | {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def paper_markdown() -> str:
    """The paper's own Table 2 means and its time ratios against its ORCA."""
    head = "| Metric | Method | " + " | ".join(f"N={n}" for n in PAPER_N) + " |"
    lines = [head, "|---|---|" + "---|" * len(PAPER_N)]
    labels = dict(CELLS)
    for key, methods in PAPER_TABLE2.items():
        for i, (m, vals) in enumerate(methods.items()):
            lines.append(f"| {labels[key] if i == 0 else ''} | {m} | " + " | ".join(f"{v:.3f}" for v in vals) + " |")
    orca = PAPER_TABLE2["time_spent_s"]["ORCA"]
    lines.append("| Time / ORCA time | (ratio of means) | " + " | ".join("" for _ in PAPER_N) + " |")
    for m, vals in PAPER_TABLE2["time_spent_s"].items():
        lines.append(f"| | {m} | " + " | ".join(f"{v / o:.3f}" for v, o in zip(vals, orca)) + " |")
    return "\n".join(lines) + "\n"


PAPER_OF = (("orca-paper", "ORCA"), ("orca-tuned", "ORCA"), ("supervised", "Supervised"), ("e2e-rl", "RL (Long)"),
            ("two-stage", "RL (Long)"), ("hnrn", "HNRN"))
"""Our method -> the paper's row it is compared with (the paper's RL row is Long et al.; our
two-stage regime has no row of its own in the paper, so it is shown against that one too)."""


TIME_REFERENCE = "orca-tuned"


def headline_markdown(rows: list[dict], episodes: int, seed: int) -> str:
    """README's headline: per scenario, hnrn's and orca-tuned's success and time spent, hnrn's
    time as a ratio of orca-tuned's, and the paper's HNRN success and its time ratio to its ORCA."""
    by = {(r["method"], r["scenario"]): r for r in rows}
    n_of = dict(zip(PAPER_SCENARIOS, PAPER_N))
    lines = [f"Seeds {seed}..{seed + episodes - 1}; success / time spent (s, last arrival); ratio = hnrn time / orca-tuned time.",
             "", "| scenario | hnrn | orca-tuned | ratio | paper HNRN (success, time / its ORCA) |", "|---|---|---|---|---|"]
    for sc in PAPER_SCENARIOS:
        h, o = by.get(("hnrn", sc)), by.get((TIME_REFERENCE, sc))
        if h is None or o is None:
            continue
        th, to = _num(h.get("time_spent_s")), _num(o.get("time_spent_s"))
        ratio = "n/a" if math.isnan(th) or math.isnan(to) else f"{th / to:.2f}"
        i = PAPER_N.index(n_of[sc])
        paper = (f"{PAPER_TABLE2['success_rate']['HNRN'][i]:.2f}, "
                 f"{PAPER_TABLE2['time_spent_s']['HNRN'][i] / PAPER_TABLE2['time_spent_s']['ORCA'][i]:.2f}")
        def cell(success, t):
            return f"{_num(success):.2f} / " + ("n/a" if math.isnan(t) else f"{t:.1f}")

        lines.append(f"| {sc} | {cell(h['success_rate'], th)} | {cell(o['success_rate'], to)} | {ratio} | {paper} |")
    return "\n".join(lines) + "\n"


def comparison_markdown(rows: list[dict]) -> str:
    """Paper vs ours, cell by cell ("paper / ours"), for the methods the paper has, on its N.
    Time is compared as the ratio against each side's own ORCA (the paper's absolute times are not reproducible from its text);
    our reference is `orca-tuned`, the ORCA that, like the paper's, solves most episodes
    (`orca-paper` has no successful episode in some cells, so no time to divide by)."""
    by = {(r["method"], r["scenario"]): r for r in rows}
    lines = ["| Metric | Method (paper / ours) | " + " | ".join(f"N={n}" for n in PAPER_N) + " |",
             "|---|---|" + "---|" * len(PAPER_N)]

    def ours(m, s, key):
        r = by.get((m, s), {})
        return _num(r.get(key)) if r.get("status") == "ok" else float("nan")

    def fmt(a, b):
        return f"{a:.3f} / " + ("n/a" if math.isnan(b) else f"{b:.3f}")

    # The paper's success + collision + "trapped" add up to 1 per robot (0.941 + 0.036 at N=20,
    # "collision scenes account for most of the failure cases"), so its success rate reads as the
    # fraction of robots that arrived; ours is the stricter fraction of episodes in which
    # every robot arrived. Both are shown.
    for key, paper_key, label in (("success_rate", "success_rate", "Success rate (ours: every robot arrived)"),
                                  ("robot_success_rate", "success_rate", "Success rate (ours: per robot)"),
                                  ("collision_rate", "collision_rate", "Collision rate"),
                                  ("time_spent_s", "time_spent_s", "Time / ORCA time (ours: / orca-tuned)")):
        for i, (m, pm) in enumerate(PAPER_OF):
            cells = []
            for j, s in enumerate(PAPER_SCENARIOS):
                p = PAPER_TABLE2[paper_key][pm][j]
                if key == "time_spent_s":
                    p = p / PAPER_TABLE2[key]["ORCA"][j]
                    o = ours(m, s, key) / ours(TIME_REFERENCE, s, key)
                else:
                    o = ours(m, s, key)
                cells.append(fmt(p, o))
            lines.append(f"| {label if i == 0 else ''} | {pm} / {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=ROW_KEYS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(r.get(k), float) and math.isnan(r[k]) else r.get(k, "")) for k in ROW_KEYS})


def read_csv(path: Path) -> list[dict]:
    with Path(path).open() as f:
        return list(csv.DictReader(f))


def replace_block(doc: Path, name: str, content: str) -> None:
    """Replace the text between `<!-- table:NAME -->` and `<!-- /table:NAME -->` (appended if absent)."""
    start, end = f"<!-- table:{name} -->", f"<!-- /table:{name} -->"
    text = doc.read_text() if doc.exists() else ""
    block = f"{start}\n{content.rstrip()}\n{end}"
    if start in text and end in text:
        text = text[:text.index(start)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    doc.write_text(text)


NUMERIC = set(ROW_KEYS) - {"method", "scenario", "status", "error"}


def merge_rows(old: list[dict], methods: list[str], scenarios: list[str], episodes: int, seed: int) -> list[dict]:
    """Cells of an earlier CSV to keep: other methods, same scenarios, episodes and seed."""
    kept = []
    for r in old:
        if r["method"] in methods or r["scenario"] not in scenarios:
            continue
        if int(float(r.get("episodes") or 0)) != episodes or int(float(r.get("seed") or -1)) != seed:
            print(f"hnrn: --merge drops {r['method']} on {r['scenario']}: made with other episodes/seed", file=sys.stderr)
            continue
        row = {k: (_num(v) if k in NUMERIC and k not in ("episodes", "seed", "n_robots") else v) for k, v in r.items()}
        for k in ("episodes", "seed", "n_robots"):
            if row.get(k) not in (None, ""):
                row[k] = int(float(row[k]))
        kept.append(row)
    return kept


def _clean(v):
    return None if isinstance(v, float) and math.isnan(v) else v


def run_table(args) -> int:
    from hnrn_core.errors import UserError
    from hnrn_core.scenarios import make_scenario

    methods = [m.strip() for m in (getattr(args, "methods", None) or ",".join(PAPER_METHODS)).split(",") if m.strip()]
    default_sc = BEYOND_SCENARIOS if getattr(args, "beyond", False) else PAPER_SCENARIOS
    scenarios = [s.strip() for s in (getattr(args, "scenarios", None) or ",".join(default_sc)).split(",") if s.strip()]
    if not methods or not scenarios:
        raise UserError("--methods and --scenarios need at least one name each")
    if args.episodes < 1:
        raise UserError(f"--episodes must be at least 1, got {args.episodes}")
    for s in scenarios:
        make_scenario(s, args.seed)
    name = getattr(args, "name", None) or ("beyond" if getattr(args, "beyond", False) else "table2")
    out_dir = Path(getattr(args, "out_dir", None) or "runs/table")
    workers = getattr(args, "workers", None) or os.cpu_count() or 1
    options = {"weights_dir": getattr(args, "weights_dir", None), "lambda_mode": getattr(args, "lambda_mode", None)}
    options = {k: v for k, v in options.items() if v is not None}
    missing = check_methods(methods, options, getattr(args, "allow_missing", False))

    weights_before = weights_digest(options.get("weights_dir"))
    t0 = time.time()
    rows = run_sweep(methods, scenarios, args.episodes, args.seed, workers, getattr(args, "max_steps", None),
                     options, missing, progress=True)
    wall = time.time() - t0
    weights_after = weights_digest(options.get("weights_dir"))
    changed = sorted(k for k in set(weights_before) | set(weights_after) if weights_before.get(k) != weights_after.get(k))
    if changed:
        print(f"hnrn: warning: weights changed during the run: {', '.join(changed)} (re-run those methods)", file=sys.stderr)
    errors = [r for r in rows if r.get("status") == "error"]
    out_dir.mkdir(parents=True, exist_ok=True)
    from hnrn_core.training.logs import command_line

    meta_path = out_dir / f"{name}.meta.json"
    cpu = sum(float(r.get("cpu_s") or 0.0) for r in rows)
    runs = [{"command": command_line(), "wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "workers": workers, "methods": methods,
             "weights_sha256": weights_after, "weights_changed_during_run": changed,
             "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}]
    if getattr(args, "merge", False) and (out_dir / f"{name}.csv").exists():
        kept = merge_rows(read_csv(out_dir / f"{name}.csv"), methods, scenarios, args.episodes, args.seed)
        rows = kept + rows
        if kept and meta_path.exists():
            runs = json.loads(meta_path.read_text()).get("runs", []) + runs
        shown = [m for m in PAPER_METHODS if any(r["method"] == m for r in rows)]
        methods = shown + [m for m in dict.fromkeys(r["method"] for r in rows) if m not in shown]
        order = {(m, sc): i for i, (m, sc) in enumerate((m, sc) for m in methods for sc in scenarios)}
        rows.sort(key=lambda r: order.get((r["method"], r["scenario"]), len(order)))
    write_csv(out_dir / f"{name}.csv", rows)
    header = "\n".join(
        f"`{r['command']}` ({', '.join(r['methods'])}: wall time {r['wall_s']:.0f} s on {r['workers']} workers, "
        + (f"{r['cpu_s']:.0f} CPU-s in the workers, " if "cpu_s" in r else "") + f"{r['date_utc']})"
        for r in runs) + f"\n\nSeeds {args.seed}..{args.seed + args.episodes - 1} for every cell.\n\n"
    md = header + markdown_table(rows, methods, scenarios)
    (out_dir / f"{name}.md").write_text(md)
    meta_path.write_text(json.dumps({"runs": runs, "episodes": args.episodes, "seed": args.seed, "methods": methods,
                                     "scenarios": scenarios}, indent=1) + "\n")
    if getattr(args, "doc", None):
        replace_block(Path(args.doc), name, md)
        if tuple(scenarios) == PAPER_SCENARIOS:
            replace_block(Path(args.doc), "paper", paper_markdown())
            replace_block(Path(args.doc), "compare", comparison_markdown(rows))
    if getattr(args, "headline", None) and tuple(scenarios) == PAPER_SCENARIOS:
        replace_block(Path(args.headline), "headline", headline_markdown(rows, args.episodes, args.seed))
    if args.json:
        print(json.dumps({"rows": [{k: _clean(r.get(k)) for k in ROW_KEYS if k in r and r.get(k) != ""} for r in rows],
                          "wall_s": round(wall, 1), "workers": workers}, sort_keys=True))
    else:
        print(md)
        print(f"wrote {out_dir / (name + '.csv')} and {out_dir / (name + '.md')} ({wall:.1f} s)")
    for r in errors:
        print(f"hnrn: error: {r['method']} on {r['scenario']}: {r['error']}", file=sys.stderr)
    return 2 if errors else 0
