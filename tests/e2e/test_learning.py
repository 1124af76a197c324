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


def test_train_ddpg_distributed_runs_the_recipe_and_resumes(tmp_path):
    """`hnrn train ddpg --distributed`: the trainer learns from a one-world fleet, evaluates,
    checkpoints, resumes with a new fleet, and leaves RUN/weights, which `hnrn evaluate` loads."""
    import json
    import subprocess
    import sys

    import numpy as np

    run = tmp_path / "run"
    base = [sys.executable, "-m", "tools.cli", "train", "ddpg", "--distributed", "--worlds", "1", "--variant", "memory",
            "--scenarios", "circle-4", "--prior-rounds", "1", "--prior-episodes", "1", "--prior-updates", "10",
            "--critic-warmup", "20", "--learning-starts", "200", "--eval-every", "30", "--eval-episodes", "1",
            "--eval-scenarios", "circle-4", "--checkpoint-every", "30", "--hidden", "32,32", "--run-dir", str(run),
            "--select-episodes", "2", "--json"]

    def train(*extra):
        out = subprocess.run(base + list(extra), capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-3000:]
        return json.loads(out.stdout.strip().splitlines()[-1])

    first = train("--updates", "60")
    assert first["sampler"] == "fleet" and first["updates"] == 60
    assert first["weights_dir"] == str(run / "weights") and first["actor"] == str(run / "weights" / "actor.npz")
    fleet = first["fleet"]
    assert fleet["rows"] >= 200 and fleet["rejected"] == 0 and fleet["experience_per_s"] > 0, fleet
    # what the robots did while the fleet trained: its episodes and their collision rate
    ran = fleet["while_training"]["w0"]
    assert ran["scenario"] == "circle-4" and ran["episodes"] >= 1 and 0.0 <= ran["collision_rate"] <= 1.0, fleet
    assert (run / "checkpoint.pt").exists() and (run / "weights" / "hmm.npz").exists()
    # the export is the actor --select compare chose, and the manifest says on what evidence
    chosen = first["selection"]
    assert chosen["rule"] == "compare" and first["selected"] == chosen["chosen"]
    assert "keys" not in chosen or (set(chosen["keys"]) == {"actor_best.npz", "actor_final.npz"} and chosen["episodes"] == 2)
    manifest = json.loads((run / "weights" / "MANIFEST.json").read_text())["actor.npz"]
    assert manifest["selection"] == chosen
    exported = np.load(run / "weights" / "actor.npz")
    with np.load(run / chosen["chosen"]) as src:
        assert all(np.array_equal(exported[k], src[k]) for k in src.files)
    again = train("--updates", "90", "--resume")
    assert again["updates"] == 90 and again["fleet"]["rows"] > 0
    ev = subprocess.run([sys.executable, "-m", "tools.cli", "evaluate", "--weights-dir", again["weights_dir"],
                         "--scenario", "circle-4", "--episodes", "1", "--json"], capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr[-2000:]
