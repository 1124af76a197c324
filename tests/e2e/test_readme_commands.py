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
import hashlib
import json
import re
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


NOT_RUN_BY_A_TEST = {"bench distributed --json", "bench policy --json", "bench ros2 --json", "bench soak --json",
               "evaluate --beyond", "serve foxglove"}
"""README forms no test runs through the command line (their code is tested in-process:
tests/services/test_bench_figures.py, tests/core/test_table.py, the launcher's --foxglove)."""


def test_every_readme_command_is_run_by_a_test():
    forms = readme_forms()
    names = {" ".join(w) for w, _ in forms}
    assert {"train hmm", "train two-stage", "demo", "scenarios", "launch", "replay", "serve router"} <= names, names
    lists = test_argv_lists()
    missing = {" ".join(w) + "".join(f" {f}" for f in sorted(flags)) for w, flags in forms
               if not covered((w, flags), lists)}
    assert sorted(missing - NOT_RUN_BY_A_TEST) == [], f"README commands no test runs: {sorted(missing - NOT_RUN_BY_A_TEST)}"
    assert NOT_RUN_BY_A_TEST <= missing, f"run by a test: take off NOT_RUN_BY_A_TEST: {sorted(NOT_RUN_BY_A_TEST - missing)}"


def test_a_readme_command_without_a_test_is_found():
    lists = test_argv_lists()
    assert covered((("train", "hmm"), frozenset()), lists)
    unknown = "no-such-" + "thing"  # not a literal: this module's own strings are scanned too
    assert not covered((("train", "hmm"), frozenset({"--" + unknown})), lists)
    assert not covered(((unknown,), frozenset()), lists)


# --- the commands, run ------------------------------------------------------------------------
def hnrn(*argv: str, cwd: Path, timeout_s: float = 300) -> subprocess.CompletedProcess:
    p = subprocess.run([HNRN, *argv], cwd=cwd, capture_output=True, text=True, timeout=timeout_s)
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
    "ddpg": (["train", "ddpg", *DDPG_TINY], "runs/ddpg/weights/actor_paper.npz"),
    "ddpg-hybrid": (["train", "ddpg", "--regime", "hybrid", *DDPG_TINY], "runs/ddpg-hybrid/weights/ddpg_hybrid.npz"),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TRAINING))
def test_training_writes_its_run_folder_and_leaves_the_shipped_weights(name, tmp_path):
    argv, written = TRAINING[name]
    before = shipped_weights()
    hnrn(*argv, cwd=tmp_path)
    assert (tmp_path / written).is_file()
    assert (tmp_path / written).with_name("MANIFEST.json").is_file()
    assert shipped_weights() == before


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
