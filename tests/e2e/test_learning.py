"""Learning through the learner service: experience from every agent reaches one DDPG, weights
come back versioned, agents swap them in between steps and report the version they run."""

from __future__ import annotations

from collections import defaultdict

import pytest

from deploy.launch import LaunchConfig, launch
from tests.e2e.test_distributed import read_mcap

pytestmark = pytest.mark.slow


def test_experience_in_weights_out(tmp_path):
    from deploy.train_distributed import initial_weights

    init = initial_weights(tmp_path / "run", seed=0)
    res = launch(LaunchConfig(
        scenario="random-4", learn=True, episodes=0, duration_s=25, max_steps=30, progress=False,
        record=str(tmp_path / "learn.mcap"), log_dir=str(tmp_path / "logs"),
        policy="hnrn", policy_options={"weights_dir": str(init), "exploration_noise": 0.3},
        learner_args=["--checkpoint-dir", str(tmp_path / "ckpt"), "--init-actor", str(init / "actor.npz"),
                      "--learning-starts", "200", "--publish-every", "0.5"]))
    assert res.returncode == 0, res.log_dir
    learner = res.learner
    assert learner["rows"] > 500 and learner["updates"] > 0 and learner["version"] >= 2, learner
    assert learner["rejected"] == {}
    assert (tmp_path / "ckpt" / "learner.pt").exists()
    topics = read_mcap(res.record)
    robots_with_experience = {t.split("/")[2] for t in topics if t.endswith("/experience")}
    assert robots_with_experience == {f"robot{i}" for i in range(4)}
    versions = [d.version for _, d, _ in topics["hnrn/w0/learner/actor"]]
    assert versions == sorted(versions) and len(set(versions)) == len(versions) >= 2
    used = defaultdict(set)
    for t, recs in topics.items():
        if t.endswith("/cmd_vel"):
            for _, d, _ in recs:
                used[t].add(d.weight_version)
    # every agent swapped in at least one published version between steps
    assert all(any(v in versions for v in vs) for vs in used.values()) and len(used) == 4


def test_distributed_training_raises_the_success_rate(tmp_path):
    """`hnrn train --distributed` from a random actor for one minute: the learned actor, fused by
    eq 9, brings circle-4 robots home where the random one crashes them all (quiet machine: 0.0 ->
    0.7 success after ~7 000 updates; the check only asks for a rise and fewer collisions)."""
    import json
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "train", "--distributed", "--scenario", "random-8", "--duration", "60",
         "--eval-scenario", "circle-4", "--eval-episodes", "10", "--run-dir", str(tmp_path / "run"), "--json"],
        capture_output=True, text=True, timeout=400)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    before, after = report["eval_initial_actor"], report["eval_learned_actor"]
    assert report["learner"]["updates"] > 0 and report["learner"]["rejected"] == {}
    assert after["success_rate"] > before["success_rate"], report
    assert after["collision_rate"] < before["collision_rate"], report
