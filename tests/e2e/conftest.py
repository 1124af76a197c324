"""Shared helpers for end-to-end runs of real processes over Zenoh on loopback."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest


def random_hnrn_weights(directory: Path, seed: int = 0) -> Path:
    """An untrained (random) memory actor next to the shipped HMM: exercises the whole HNRN path,
    the per-robot scan history included."""
    from hnrn_core.policies.actor_memory import MEMORY_DIM
    from hnrn_core.policies.hnrn import WEIGHTS_DIR

    rng = np.random.default_rng(seed)
    sizes = [MEMORY_DIM, 64, 64, 2]
    params = {}
    for i in range(len(sizes) - 1):
        params[f"w{i}"] = (rng.standard_normal((sizes[i + 1], sizes[i])) / np.sqrt(sizes[i])).astype(np.float32)
        params[f"b{i}"] = (0.1 * rng.standard_normal(sizes[i + 1])).astype(np.float32)
    directory.mkdir(parents=True, exist_ok=True)
    np.savez(directory / "actor.npz", **params)
    shutil.copy(WEIGHTS_DIR / "hmm.npz", directory / "hmm.npz")
    return directory


@pytest.fixture(scope="session")
def hnrn_weights(tmp_path_factory) -> Path:
    return random_hnrn_weights(tmp_path_factory.mktemp("weights"))


def children_of(launcher_pid: int) -> list[int]:
    """Live processes started by a launcher (they carry HNRN_PARENT_PID in their environment)."""
    tag = f"HNRN_PARENT_PID={launcher_pid}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                if tag in f.read().split(b"\0"):
                    with open(f"/proc/{entry}/stat") as s:
                        if s.read().split(")")[-1].split()[0] != "Z":
                            found.append(int(entry))
        except OSError:
            continue
    return found
