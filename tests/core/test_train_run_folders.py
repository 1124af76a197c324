"""Training commands write to a run folder by default, never over the shipped weights; `--out`
(`--weights-out` for e2e-rl) still names any folder, the shipped one included."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from hnrn_core.policies.hnrn import WEIGHTS_DIR


def parsed(module: str, *argv: str) -> argparse.Namespace:
    import importlib

    p = argparse.ArgumentParser()
    importlib.import_module(module).add_arguments(p)
    return p.parse_args(list(argv))


@pytest.mark.parametrize("module, attr, default", [
    ("tools.train_hmm", "out", "runs/hmm/weights"),
    ("tools.train_supervised", "out", "runs/supervised/weights"),
    ("tools.train_e2e_rl", "weights_out", "runs/e2e-rl/weights/e2e_rl.npz"),
    ("tools.train_two_stage", "out", "runs/two-stage/weights"),
])
def test_the_default_output_is_the_run_folder(module, attr, default):
    assert getattr(parsed(module), attr) == default
    assert not Path(default).resolve().is_relative_to(WEIGHTS_DIR.resolve())
    flag = "--weights-out" if attr == "weights_out" else "--out"
    assert getattr(parsed(module, flag, "elsewhere"), attr) == "elsewhere"


def test_train_hmm_writes_its_run_folder_and_leaves_the_shipped_weights(tmp_path, monkeypatch, capsys):
    import sys

    from tools.cli import main

    monkeypatch.setattr(sys, "argv", list(sys.argv))  # main() rewrites sys.argv
    shipped = WEIGHTS_DIR / "hmm.npz"
    before = shipped.stat().st_mtime_ns if shipped.exists() else None
    monkeypatch.chdir(tmp_path)
    rc = main(["train", "hmm", "--scenarios", "circle-2", "--episodes", "1", "--max-steps", "30", "--states", "2",
               "--n-iter", "2"])
    assert rc == 0
    written = tmp_path / "runs" / "hmm" / "weights" / "hmm.npz"
    assert written.exists() and (tmp_path / "runs" / "hmm" / "weights" / "MANIFEST.json").exists()
    assert f"wrote {Path('runs/hmm/weights/hmm.npz')}" in capsys.readouterr().out
    assert (shipped.stat().st_mtime_ns if shipped.exists() else None) == before
