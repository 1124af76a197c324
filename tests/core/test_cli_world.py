"""`hnrn world dump`, `hnrn render`, `hnrn bench world`: what they print and write."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hnrn_core import geometry, lidar
from hnrn_core.errors import UserError
from hnrn_core.policies.target import TargetPolicy
from hnrn_core.rollout import run_episode
from hnrn_core.scenarios import make_scenario
from hnrn_core.world import World
from tools.cli import main

HNRN = Path(sys.executable).parent / "hnrn"


@pytest.fixture
def cli(monkeypatch, capsys):
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # main() rewrites sys.argv

    def call(*argv):
        rc = main(list(argv))
        out = capsys.readouterr()
        return rc, out.out, out.err

    return call


def test_world_dump_json_from_the_console_script():
    """The outside check: recompute every dumped scan from the dumped poses and obstacles."""
    out = subprocess.run([str(HNRN), "world", "dump", "--scenario", "obstacles-4", "--seed", "3", "--steps", "5", "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    d = json.loads(lines[0])
    assert d["scenario"] == "obstacles-4" and d["seed"] == 3 and d["lidar"]["n_beams"] == 360
    assert [s["step"] for s in d["steps"]] == list(range(6))
    circles = np.array(d["obstacles"]["circles"]).reshape(-1, 3)
    boxes = np.array(d["obstacles"]["boxes"]).reshape(-1, 5)
    sc = make_scenario("obstacles-4", 3)
    np.testing.assert_array_equal(circles, sc.obstacles.circles)
    segs = np.concatenate([geometry.arena_segments(d["arena_half_m"]), geometry.box_segments(boxes)])
    for s in d["steps"]:
        rs = s["robots"]
        assert len(rs) == 4 and all(len(r["scan"]) == 360 for r in rs)
        x, y, yaw, rad = (np.array([r[k] for r in rs]) for k in ("x", "y", "yaw", "radius"))
        ref = lidar.brute_force_scans(x, y, yaw, rad, circles, segs, 360, 0.12, 3.5)
        np.testing.assert_allclose(np.array([r["scan"] for r in rs]), ref, rtol=0, atol=1e-6)
    # the poses are the in-process roll-out's with the target controller (the go-to-goal command)
    res = run_episode(World(sc), TargetPolicy(), seed=3, max_steps=5, record=True)
    dumped = np.array([[[r["x"], r["y"], r["yaw"]] for r in s["robots"]] for s in d["steps"]])
    np.testing.assert_array_equal(dumped, np.array(res.trajectory.poses))
    assert np.all(np.abs(dumped[-1] - dumped[0]).sum(axis=1) > 0.05)


def test_world_dump_text_summary_and_errors(cli):
    rc, out, _ = cli("world", "dump", "--scenario", "circle-2", "--steps", "2")
    assert rc == 0 and "circle-2 seed 0: 2 robots" in out and out.count("step ") == 3
    rc, _, err = cli("world", "dump", "--scenario", "nope-3")
    assert rc == 2 and "unknown scenario" in err and len(err.strip().splitlines()) == 1
    rc, _, err = cli("world")
    assert rc == 2 and "world dump" in err


def test_render_writes_a_png(cli, tmp_path):
    out = tmp_path / "run.png"
    rc, printed, _ = cli("render", "--scenario", "obstacles-6", "--seed", "1", "--out", str(out), "--max-steps", "40")
    assert rc == 0 and printed.strip() == str(out)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    rc, _, _ = cli("render", "--scenario", "doorway-6", "--layout-only", "--out", str(tmp_path / "layout.png"))
    assert rc == 0 and (tmp_path / "layout.png").stat().st_size > 20_000
    rc, _, err = cli("render", "--out", str(tmp_path / "x.jpg"))
    assert rc == 2 and ".png" in err
    rc, _, _ = cli("render", "--scenario", "obstacles-3", "--layout-only", "--show-scan", "1", "--out", str(tmp_path / "s.png"))
    assert rc == 0 and (tmp_path / "s.png").stat().st_size > 20_000
    rc, _, err = cli("render", "--scenario", "circle-2", "--show-scan", "5", "--out", str(tmp_path / "bad.png"))
    assert rc == 2 and "robot index 0..1" in err


def test_draw_episode_is_reusable_and_checks_shapes(tmp_path):
    from tools.drawing import draw_episode

    sc = make_scenario("hetero-5", 0)
    poses = np.stack([np.column_stack([sc.starts + t * 0.01, sc.yaws]) for t in range(30)])
    p = draw_episode(sc, poses, tmp_path / "sub" / "traj.png", title="five robots",
                     collided=np.array([True, False, False, False, False]))
    assert p.exists() and p.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="shape"):
        draw_episode(sc, poses[:, :3], tmp_path / "bad.png")


def test_bench_world_prints_one_json_line(cli):
    rc, out, _ = cli("bench", "world", "--agents", "4", "--beams", "36", "--steps", "20", "--pybullet-steps", "2",
                     "--repeats", "1", "--no-pin", "--json")
    assert rc == 0
    lines = out.strip().splitlines()
    assert len(lines) == 1
    res = json.loads(lines[0])
    assert res["agents"] == 4 and res["beams"] == 36 and res["scenario"] == "random-4"
    for k in ("steps_per_s", "pybullet_steps_per_s", "speedup_vs_pybullet"):
        assert res[k] > 0
    assert res["speedup_vs_pybullet"] == pytest.approx(res["steps_per_s"] / res["pybullet_steps_per_s"], rel=1e-9)


def test_bench_dispatcher(cli):
    from tools import bench

    rc, _, err = cli("bench")
    assert rc == 2 and "name a benchmark" in err
    with pytest.raises(UserError, match="not available"):
        bench._load("nothing", "tools.bench_nothing_here")
    names = [n for n, _, _ in bench.BENCHES]
    assert {"world", "distributed", "soak", "policy", "hazard"} <= set(names)
    with pytest.raises(SystemExit):
        cli("bench", "--help")
