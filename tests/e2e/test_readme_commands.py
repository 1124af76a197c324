"""Every command the README shows is run by a test, through the `hnrn` entry point, with a tiny
budget; training commands write to their run folder and leave the shipped weights as they are.

`test_every_readme_command_is_run_by_a_test` reads the README's `hnrn ...` spans (the command
table and the prose), expands their alternatives (`train hmm | ddpg`), and makes of each the
command with its leading option, plus the command with each option in brackets (`[--verify]`)
or, for a command without alternatives, named in its table row's description (`--worlds N`).
It looks for each form among the arguments written in the tests (lists, tuples, call
arguments): a new README command without a test fails it."""

from __future__ import annotations

import ast
import csv
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hnrn_core.policies.hnrn import WEIGHTS_DIR
from services.transport import free_port

ROOT = Path(__file__).resolve().parents[2]
HNRN = str(Path(sys.executable).parent / "hnrn")


# --- the README's commands and the tests' argument lists -----------------------------------
def readme_forms() -> list[tuple[tuple[str, ...], frozenset[str]]]:
    """(command words, flags) of every form of every `hnrn ...` span in the README."""
    text = (ROOT / "README.md").read_text()
    forms = []
    for row in text.splitlines():
        spans = re.findall(r"`(hnrn [^`]+)`", row)
        described = [s for s in re.findall(r"`(--[a-z0-9-]+)[^`]*`", row)]  # "(`--mode realtime`, `--learn`)"
        for i, span in enumerate(spans):
            forms += expand(span.replace("\\|", "|"), described if i == 0 and row.startswith("|") else [])
    return forms


def expand(span: str, described: list[str]) -> list[tuple[tuple[str, ...], frozenset[str]]]:
    optional = re.findall(r"\[(--[a-z0-9-]+)[^\]]*\]", span)
    tokens = re.sub(r"\[[^\]]*\]", " ", span).split()[1:]
    words: list[list[str]] = []
    flags = []
    for i, tok in enumerate(tokens):
        if tok.startswith("--"):
            flags.append(tok)
        elif not flags and tok != "..." and not re.search(r"[./]", tok) and not (i and tokens[i - 1] == "|"):
            if tok != "|":
                words.append([tok])
        elif tok != "|" and i and tokens[i - 1] == "|" and not flags:
            words[-1].append(tok)  # an alternative of the last word
    alternatives = _product(words)
    extra = optional + (described if len(alternatives) == 1 else [])
    out = []
    for alternative in alternatives:
        out.append((tuple(alternative), frozenset(flags[:1])))
        out += [(tuple(alternative), frozenset({f})) for f in extra]
    return out


def _product(words: list[list[str]]) -> list[list[str]]:
    combos: list[list[str]] = [[]]
    for choices in words:
        combos = [c + [w] for c in combos for w in choices]
    return combos


def test_argv_lists() -> list[list[list[str]]]:
    """Per test module, the strings of every list, tuple and call's arguments written in it."""
    out = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        lists = []
        for node in ast.walk(ast.parse(path.read_text())):
            elements = node.elts if isinstance(node, (ast.List, ast.Tuple)) else node.args if isinstance(node, ast.Call) else []
            strings = [e.value for e in elements if isinstance(e, ast.Constant) and isinstance(e.value, str)]
            if strings:
                lists.append(strings)
        out.append(lists)
    return out


test_argv_lists.__test__ = False  # a helper, not a test


def covered(form, modules) -> bool:
    """A module runs the command words (in one list) with the flags (in that list, or in one its
    runner adds to it: `run_factory("--respawn")` of a fixture that writes `launch`)."""
    words, flags = form
    n = len(words)
    for lists in modules:
        for argv in lists:
            for i in range(len(argv) - n + 1):
                if argv[i:i + n] == list(words) and (flags <= set(argv[i + n:]) or all(
                        any(f in other for other in lists) for f in flags)):
                    return True
    return False


def test_every_readme_command_is_run_by_a_test():
    forms = readme_forms()
    names = {" ".join(w) for w, _ in forms}
    assert {"train hmm", "train two-stage", "demo", "scenarios", "launch", "replay", "serve router"} <= names, names
    lists = test_argv_lists()
    missing = {" ".join(w) + "".join(f" {f}" for f in sorted(flags)) for w, flags in forms
               if not covered((w, flags), lists)}
    assert sorted(missing) == [], f"README commands no test runs: {sorted(missing)}"


def test_a_readme_command_without_a_test_is_found():
    lists = test_argv_lists()
    assert covered((("train", "hmm"), frozenset()), lists)
    unknown = "no-such-" + "thing"  # not a literal: this module's own strings are scanned too
    assert not covered((("train", "hmm"), frozenset({"--" + unknown})), lists)
    assert not covered(((unknown,), frozenset()), lists)


# --- the commands, run ------------------------------------------------------------------------
def hnrn(*argv: str, cwd: Path, timeout_s: float = 300, env: dict | None = None) -> subprocess.CompletedProcess:
    p = subprocess.run([HNRN, *argv], cwd=cwd, capture_output=True, text=True, timeout=timeout_s, env=env)
    assert p.returncode == 0, f"hnrn {' '.join(argv)}: exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
    return p


def shipped_weights() -> dict[str, str]:
    return {str(p.relative_to(WEIGHTS_DIR)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(WEIGHTS_DIR.rglob("*")) if p.is_file()}


def test_scenarios_lists_the_families(tmp_path):
    out = hnrn("scenarios", cwd=tmp_path).stdout
    assert all(f"{family}-N" in out for family in ("circle", "random", "obstacles", "hetero", "doorway"))


DDPG_TINY = ("--updates", "20", "--learning-starts", "64", "--worlds", "1", "--scenarios", "ring-8", "--eval-every", "0")

TRAINING = {
    "hmm": (["train", "hmm", "--scenarios", "circle-2", "--episodes", "1", "--max-steps", "30", "--states", "2",
             "--n-iter", "2"], "runs/hmm/weights/hmm.npz"),
    "supervised": (["train", "supervised", "--scenarios", "circle-2", "--episodes", "1", "--max-steps", "30",
                    "--epochs", "1", "--eval-episodes", "1"], "runs/supervised/weights/supervised.npz"),
    "e2e-rl": (["train", "e2e-rl", "--iterations", "1", "--rows", "64", "--worlds", "1", "--scenarios", "circle-2",
                "--epochs", "1", "--minibatch", "32", "--eval-every", "1", "--eval-episodes", "1", "--no-progress"],
               "runs/e2e-rl/weights/e2e_rl.npz"),
    "two-stage": (["train", "two-stage", *DDPG_TINY, "--stage1-worlds", "1"], "runs/two-stage/weights/two_stage.npz"),
    "ddpg": (["train", "ddpg", *DDPG_TINY, "--prior-rounds", "1", "--prior-episodes", "1", "--prior-updates", "10"],
             "runs/ddpg/weights/actor.npz"),
    "ddpg-paper": (["train", "ddpg", "--variant", "hnrn", *DDPG_TINY, "--prior-updates", "10"],
                   "runs/ddpg/weights/actor_paper.npz"),
    "ddpg-hybrid": (["train", "ddpg", "--regime", "hybrid", *DDPG_TINY], "runs/ddpg-hybrid/weights/ddpg_hybrid.npz"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TRAINING))
def test_training_writes_its_run_folder_and_leaves_the_shipped_weights(name, tmp_path):
    argv, written = TRAINING[name]
    before = shipped_weights()
    hnrn(*argv, cwd=tmp_path)
    assert (tmp_path / written).is_file()
    manifest = json.loads((tmp_path / written).with_name("MANIFEST.json").read_text())
    assert shipped_weights() == before
    if name == "ddpg":  # no --variant: the shipped actor's recipe, recorded in full beside the command
        config = manifest["actor.npz"]["train_config"]
        assert (config["variant"], config["prior"], config["ddpg"]["hidden"]) == ("memory", "orca", [256, 256])


@pytest.mark.slow
def test_demo_records_renders_and_verifies_then_replay_modes_read_its_recording(tmp_path):
    out = hnrn("demo", "--scenario", "circle-2", "--out-dir", "demo", "--foxglove", "--foxglove-port", str(free_port()),
               cwd=tmp_path).stdout
    mcap, png = tmp_path / "demo" / "circle-2-seed0.mcap", tmp_path / "demo" / "circle-2-seed0.png"
    assert "(reproducible)" in out and mcap.stat().st_size > 0 and png.stat().st_size > 0
    hnrn("replay", str(mcap), "--render", "again.png", cwd=tmp_path)
    assert (tmp_path / "again.png").stat().st_size > 0
    assert "verified=True" in hnrn("replay", str(mcap), "--verify", cwd=tmp_path).stdout
    hnrn("replay", str(mcap), "--recover", "--output", "fixed.mcap", cwd=tmp_path)
    assert (tmp_path / "fixed.mcap").stat().st_size > 0
    republished = hnrn("replay", str(mcap), "--speed", "100", "--listen", f"tcp/127.0.0.1:{free_port()}",
                       cwd=tmp_path).stdout
    recorded = int(re.search(r"messages: (\d+)", republished).group(1))
    assert f"republished: {recorded}" in republished


@pytest.mark.slow
def test_launch_with_two_worlds_and_the_foxglove_bridge(tmp_path):
    port = free_port()
    p = hnrn("launch", "--scenario", "circle-2", "--policy", "target", "--worlds", "2", "--foxglove",
             "--foxglove-port", str(port), "--episodes", "1", "--max-steps", "40", "--record", "run.mcap",
             "--no-progress", "--json", cwd=tmp_path)
    assert f"ws://127.0.0.1:{port}" in p.stdout + p.stderr
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert sorted(w["world"] for w in summary["worlds"]) == ["w0", "w1"]
    assert (tmp_path / "run.mcap").stat().st_size > 0
    # each world numbers its episodes from 0: the replay keeps them apart and re-simulates both
    verified = hnrn("replay", "run.mcap", "--verify", "--json", cwd=tmp_path)
    report = json.loads(verified.stdout.strip().splitlines()[-1])
    assert report["episodes"] == 2
    assert sorted((r["world"], r["episode"]) for r in report["verify"]) == [("w0", 0), ("w1", 0)]
    assert all(r["verified"] and r["max_divergence"] == 0.0 for r in report["verify"])


# --- the benchmarks, the beyond-paper table and the Foxglove bridge, with tiny budgets ----------
def last_json(p: subprocess.CompletedProcess) -> dict:
    return json.loads([line for line in p.stdout.splitlines() if line.startswith("{")][-1])


def in_tmp(tmp_path: Path) -> dict:
    """The environment with the temporary folders the benches make (launch logs) under tmp_path."""
    return dict(os.environ, TMPDIR=str(tmp_path))


@pytest.mark.slow
def test_bench_distributed_prints_its_figures_as_one_json_line(tmp_path):
    out = last_json(hnrn("bench", "distributed", "--agents", "2", "--steps", "30", "--realtime-steps", "20",
                         "--pings", "20", "--json", cwd=tmp_path, env=in_tmp(tmp_path)))
    assert (out["agents"], out["scenario"], out["lockstep_steps"], out["realtime_steps"]) == (2, "random-2", 30, 20)
    assert out["zenoh_rtt_samples"] == 20 and out["zenoh_rtt_ms_p50"] > 0
    assert out["matches_in_process"] is True and out["max_pose_difference_vs_in_process"] <= 1e-9
    assert out["steps_per_s"] > 0 and out["startup_s"] > 0 and out["agent_rss_mb"] > 0
    assert 0 < out["latency_ms_p50"] <= out["latency_ms_p99"]
    assert out["agent_cpu_us_per_step"]["agents"] == 2
    assert set(out["goals_met"]) == {"steps_per_s>=50", "latency_p99<20ms", "startup<10s", "agent_rss<80MB"}


@pytest.mark.slow
def test_bench_policy_prints_its_figures_as_one_json_line(tmp_path):
    out = last_json(hnrn("bench", "policy", "--repeat", "5", "--json", cwd=tmp_path))
    assert out["bench"] == "policy" and out["window_steps"] == 30
    figures = ("hmmlearn_predict_window_ms", "filter_update_1_robot_ms", "filter_update_32_robots_ms",
               "hnrn_act_1_robots_ms", "hnrn_act_32_robots_ms", "agent_step_cold_us", "agent_policy_load_s",
               "agent_policy_max_rss_mb", "speedup_vs_predict")
    assert all(out[k] > 0 for k in figures), out


@pytest.mark.slow
def test_bench_soak_survives_its_faults_and_accounts_for_every_message(tmp_path):
    out = last_json(hnrn("bench", "soak", "--agents", "2", "--minutes", "0.2", "--fault-every", "4",
                         "--recorder-every", "2", "--policy", "target", "--rss-every", "4", "--out-dir", "soak",
                         "--json", cwd=tmp_path, env=in_tmp(tmp_path)))
    assert out["out_dir"] == str(tmp_path / "soak")  # a relative --out-dir is the caller's, not the services'
    assert (out["agents"], out["scenario"], out["policy"]) == (2, "random-2", "target")
    assert out["world_result_written"] and out["world_error"] is None and out["steps"] > 0
    assert out["faults_injected"] >= 1 and out["faults_survived"] == out["faults_injected"], out["faults"]
    assert sum(f["injected"] for f in out["faults"].values()) == out["faults_injected"]
    assert out["messages_published"] > 0 and out["messages_recorded"] > 0
    assert out["messages_lost"] == out["messages_lost_graceful"] + out["messages_lost_during_faults"]
    assert set(out["max_rss_mb"]) >= {"router", "world", "agent", "recorder"}
    assert all((tmp_path / "soak" / r["file"]).stat().st_size > 0 for r in out["recordings"])


@pytest.mark.slow
def test_bench_ros2_round_trip_and_fleet_bridge_on_a_domain_of_their_own(tmp_path):
    import importlib.util

    if any(importlib.util.find_spec(m) is None for m in ("rclpy", "rosbags")):
        pytest.skip("the ros2 extra is not installed")
    from tests.ros2.rosenv import new_domain_id, ros_env

    domain = new_domain_id()
    p = hnrn("bench", "ros2", "--samples", "5", "--robots", "2", "--steps", "5", "--domain-id", str(domain), "--json",
             cwd=tmp_path, env=dict(ros_env(domain), TMPDIR=str(tmp_path)))  # its log folders under tmp_path
    rt, fb = last_json(p)["round_trip"], last_json(p)["fleet_bridge"]
    assert rt["domain_id"] == domain and fb["domain_id"] == domain + 1
    for path in ("rclpy", "bridge", "rclpy_policy"):
        assert rt[path]["n"] >= 5 and 0 < rt[path]["p50_ms"] <= rt[path]["p99_ms"], rt
    assert rt["agent_policy_ms_p50"] > 0 and "bridge_added_ms" in rt
    assert 0 < rt["rclpy_policy_compute_ms_p50"] <= rt["rclpy_policy_callback_ms_p50"], rt
    assert rt["bridge_added_over_rclpy_policy_ms"] == round(rt["bridge"]["p50_ms"] - rt["rclpy_policy"]["p50_ms"], 3)
    assert rt["rclpy_policy_executor"] == "loop"
    # the policy node spun by rclpy's own executor answers as well
    out = last_json(hnrn("bench", "ros2", "--samples", "5", "--skip-fleet", "--policy-executor", "rclpy", "--domain-id",
                         str(domain), "--json", cwd=tmp_path, env=dict(ros_env(domain), TMPDIR=str(tmp_path))))
    rt = out["round_trip"]
    assert rt["rclpy_policy_executor"] == "rclpy" and "fleet_bridge" not in out
    assert rt["rclpy_policy"]["n"] >= 5 and 0 < rt["rclpy_policy_compute_ms_p50"] <= rt["rclpy_policy_callback_ms_p50"], rt
    assert (fb["robots"], fb["steps"]) == (2, 5) and fb["states_bridged"] > 0 and fb["bridge_cpu_per_step_ms"] > 0
    assert set(fb["listener_received"]) == {"scan", "odom"}


@pytest.mark.slow
def test_evaluate_beyond_table_writes_csv_markdown_and_the_doc_block(tmp_path):
    doc = tmp_path / "results.md"
    doc.write_text("# Results\n\nkept\n\n<!-- table:beyond -->\nstale\n<!-- /table:beyond -->\n\nkept too\n")
    hnrn("evaluate", "--table", "--beyond", "--episodes", "1", "--methods", "hnrn", "--max-steps", "30",
         "--workers", "1", "--out-dir", "table", "--doc", str(doc), cwd=tmp_path)
    beyond = ["obstacles-8", "obstacles-16", "hetero-8", "hetero-16", "doorway-8", "doorway-16"]
    rows = list(csv.DictReader((tmp_path / "table" / "beyond.csv").open()))
    assert [r["scenario"] for r in rows] == beyond
    assert all((r["method"], r["episodes"], r["status"]) == ("hnrn", "1", "ok") for r in rows), rows
    assert all(0 <= float(r["success_rate"]) + float(r["collision_rate"]) + float(r["timeout_rate"]) <= 1 + 1e-9
               for r in rows)
    md = (tmp_path / "table" / "beyond.md").read_text()
    assert f"| Metric | Method | {' | '.join(beyond)} |" in md and "| Success rate | hnrn |" in md
    text = doc.read_text()
    assert "stale" not in text and "| Success rate | hnrn |" in text and "kept\n" in text and "kept too" in text


@pytest.mark.slow
def test_serve_foxglove_serves_a_running_world_and_ends_on_sigterm(tmp_path):
    from services.transport import wait_for_port
    from tools.faults import Cluster

    port = free_port()
    with Cluster(tmp_path / "logs") as cluster, open(tmp_path / "foxglove.log", "w") as log:
        bridge = subprocess.Popen([HNRN, "serve", "foxglove", "--connect", cluster.endpoint, "--port", str(port)],
                                  cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT)
        try:
            assert wait_for_port("127.0.0.1", port, 60), (tmp_path / "foxglove.log").read_text()
            for robot in ("robot0", "robot1"):
                cluster.start(robot, "agent", ["--robot", robot, "--policy", "target"])
            cluster.start("world", "world", ["--scenario", "circle-2", "--episodes", "1", "--max-steps", "30"])
            assert cluster.wait("world", 120) == 0, cluster.log("world")
            bridge.send_signal(signal.SIGTERM)
            rc = bridge.wait(timeout=30)
        finally:
            if bridge.poll() is None:
                bridge.kill()
                bridge.wait()
    out = (tmp_path / "foxglove.log").read_text()
    assert rc == 0, out
    assert f"foxglove: serving ws://127.0.0.1:{port}" in out
    served = re.search(r"foxglove: (\d+) messages served, (\d+) not ours skipped, (\d+) refused", out)
    assert served and int(served.group(1)) > 0 and served.group(3) == "0", out
