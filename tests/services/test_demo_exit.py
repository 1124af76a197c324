"""`hnrn demo` fails (exit 1, one line naming what) when its episode fails or its replay diverges."""

from __future__ import annotations

import argparse

import pytest

from deploy.launch import LaunchResult
from tools import demo, replay


def _args(tmp_path):
    return argparse.Namespace(scenario="circle-4", seed=0, mode="lockstep", out_dir=str(tmp_path), policy="target",
                              foxglove=False, foxglove_port=8765)


def _result(success: bool) -> LaunchResult:
    ep = {"episode": 0, "seed": 0, "steps": 10, "wall_s": 1.0, "lost": 0,
          "metrics": {"success": success, "robot_success_rate": 1.0 if success else 0.5, "collision_rate": 0.0,
                      "time_spent_s": 1.0}}
    return LaunchResult(0, [{"world": "w0", "episodes": [ep]}], 1.0, 2.0, 50.0, "x.mcap", "logs")


@pytest.fixture
def fake_run(monkeypatch):
    def make(success: bool, verified: bool):
        monkeypatch.setattr(demo, "launch", lambda cfg: _result(success))
        rec = replay.Recording("x.mcap", {("w0", 0): replay.EpisodeRecord(0, "w0")}, 10, False, None, None)
        monkeypatch.setattr(replay, "load", lambda path: rec)
        monkeypatch.setattr(replay, "render", lambda rec, path: [path])
        monkeypatch.setattr(replay, "verify_episode", lambda ep: {"episode": 0, "steps": 10, "verified": verified,
                                                                  "max_divergence": 0.0 if verified else 0.5})
    return make


@pytest.mark.parametrize("success,verified,code,words", [
    (True, True, 0, None), (True, False, 1, "diverges"), (False, True, 1, "failed"), (False, False, 1, "diverges")])
def test_demo_exit_code(fake_run, tmp_path, capsys, success, verified, code, words):
    fake_run(success, verified)
    assert demo.run(_args(tmp_path)) == code
    err = capsys.readouterr().err
    if words is None:
        assert "hnrn demo:" not in err
    else:
        assert len([line for line in err.splitlines() if line.startswith("hnrn demo:")]) == 1 and words in err, err
