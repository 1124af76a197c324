"""Fig 4 from tiny hand-made logs: a PNG and the plateau summary."""

import json

import numpy as np

from tools.cli import main
from tools.plots import fig4, plateau_index


def _write(path, updates, loss, success):
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["update,wall_s,actor_loss,critic_loss,reward,eval_success_rate"]
    for u, l, s in zip(updates, loss, success):
        lines.append(f"{u},{u / 10},{l},0.1,-0.2,{'' if s is None else s}")
    path.write_text("\n".join(lines) + "\n")


def test_plateau_index():
    y = np.array([5.0, 4.0, 2.0, 1.05, 1.0, 0.98, 1.0, 1.01, 1.0, 0.99])
    assert plateau_index(y, 0.1) == 3
    assert plateau_index(np.ones(4), 0.1) == -1  # never moved
    assert plateau_index(np.arange(10.0), 0.1) == -1  # still rising at the end


def test_fig4_png_and_summary(tmp_path):
    u = list(range(100, 1100, 100))
    _write(tmp_path / "co" / "train.csv", u, [3, 2, 1, 1, 1, 1, 1, 1, 1, 1], [0.2, None, 0.6, None, 0.8, None, 0.8, None, 0.8, 0.8])
    _write(tmp_path / "hy" / "train.csv", u, [9, 8, 7, 6, 5, 4, 3, 2, 2, 2], [0, None, 0, None, 0.1, None, 0.3, None, 0.5, 0.5])
    (tmp_path / "ts").mkdir()
    (tmp_path / "ts" / "regime.json").write_text(json.dumps({"stage1_updates": 400}))
    _write(tmp_path / "ts" / "train.csv", u, [2, 1, 1, 3, 2, 1, 1, 1, 1, 1], [0, None, 0, None, 0.4, None, 0.6, None, 0.6, 0.6])
    out = tmp_path / "fig4.png"
    res = fig4({"collision-only": tmp_path / "co" / "train.csv", "hybrid": tmp_path / "hy" / "train.csv",
                "two-stage": tmp_path / "ts" / "train.csv"}, out, window=1)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    r = res["regimes"]
    assert r["collision-only"]["actor_loss_plateau_update"] == 300
    assert r["hybrid"]["actor_loss_plateau_update"] == 800
    assert r["two-stage"]["stage_switch_update"] == 400
    assert r["collision-only"]["success_final"] == 0.8


def test_cli_rejects_missing_log(tmp_path, capsys):
    assert main(["plots", "fig4", "--logs", f"hybrid={tmp_path / 'nope.csv'}", "--out", str(tmp_path / "x.png")]) == 2
    assert "not found" in capsys.readouterr().err
