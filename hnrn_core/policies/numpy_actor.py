"""Torch-free inference of the collision-avoidance actor (the paper's actor input), for agent processes.

The trained torch actor is exported as plain arrays (npz); this module evaluates the same MLP
with numpy so that an agent starts fast and stays small. It must never import torch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hnrn_core.errors import MissingWeights, UserError

ACTOR_BEAMS = 60
"""Design choice (ours): the 360-beam scan is min-pooled to 60 sectors of 6 degrees. Min-pooling
keeps the nearest return of each sector, so a thin obstacle is never averaged away; 60 sectors
keep a robot at 3 m (0.45 m wide, ~8.6 degrees) visible in at least one sector."""


def _sector_index(n_in: int, beams: int) -> np.ndarray:
    """(beams, k) beam indices of each sector, sector 0 centred straight ahead: row j is what
    `np.roll(scan, k // 2)` puts in columns [j k, (j + 1) k). Cached per layout: an agent pools
    the same 360 beams every step, and the index replaces np.roll's copy and Python overhead."""
    idx = _SECTOR_INDEX.get((n_in, beams))
    if idx is None:
        k = n_in // beams
        idx = ((np.arange(n_in) - k // 2) % n_in).reshape(beams, k)
        idx.setflags(write=False)
        _SECTOR_INDEX[(n_in, beams)] = idx
    return idx


_SECTOR_INDEX: dict[tuple[int, int], np.ndarray] = {}


def actor_input(scan_m: np.ndarray, range_max_m: float, beams: int = ACTOR_BEAMS) -> np.ndarray:
    """The ONE preprocessing of a laser scan for the actor: min-pool to `beams` sectors centred
    on the beams' directions (sector 0 straight ahead), divide by the max range -> [0, 1] float32.

    Speed (every agent runs this twice per step): a cached gather replaces np.roll, and the clip
    and the division run in place on the pooled array. `np.minimum(r, np.maximum(0, x))` is
    np.clip's own definition (signed zeros and NaN included), so the values are bit for bit
    those of `np.clip(pooled, 0, r) / r` (tests/core/test_numpy_actor.py compares the two)."""
    scan = np.asarray(scan_m, dtype=np.float64)
    if scan.ndim == 1:
        scan = scan[None, :]
    if scan.ndim != 2:
        raise ValueError(f"scan must have shape (N, beams), got {scan.shape}")
    n_in = scan.shape[1]
    if n_in == beams:
        pooled = np.array(scan)  # a copy: the ufuncs below write in place
    elif n_in % beams == 0:
        pooled = np.minimum.reduce(scan.take(_sector_index(n_in, beams), axis=1), axis=2)  # = .min(axis=2)
    else:
        raise ValueError(f"scan has {n_in} beams, which is not a multiple of the actor's {beams} sectors")
    np.maximum(0.0, pooled, out=pooled)
    np.minimum(range_max_m, pooled, out=pooled)
    if range_max_m != 1.0:  # x / 1.0 is x (IEEE): the hazard's 1 m features skip a call
        np.divide(pooled, range_max_m, out=pooled)
    return pooled.astype(np.float32)


class NumpyActor:
    """MLP `x -> relu(W0 x + b0) -> ... -> tanh(Wk h + bk)`; params named w0, b0, w1, b1, ...
    (torch nn.Linear layout: w has shape (out, in))."""

    def __init__(self, params: dict[str, np.ndarray]):
        n = sum(1 for k in params if k.startswith("w") and k[1:].isdigit())
        if n == 0:
            raise UserError("actor parameters have no layers (expected keys w0, b0, w1, b1, ...)")
        self._w = [np.asarray(params[f"w{i}"], dtype=np.float64) for i in range(n)]
        self._b = [np.asarray(params[f"b{i}"], dtype=np.float64) for i in range(n)]
        for i in range(1, n):
            if self._w[i].shape[1] != self._w[i - 1].shape[0]:
                raise UserError(f"actor layer {i} expects {self._w[i].shape[1]} inputs, layer {i-1} gives {self._w[i-1].shape[0]}")
        self._raw = {k: np.asarray(v) for k, v in params.items()}
        # The layers as __call__ walks them, transposes made once (the same views `w.T` gives,
        # so the same BLAS call and bit for bit the same products).
        self._layers = [(w.T, b) for w, b in zip(self._w, self._b)]

    @classmethod
    def from_params(cls, params: dict[str, np.ndarray]) -> "NumpyActor":
        return cls(params)

    @classmethod
    def from_npz(cls, path) -> "NumpyActor":
        path = Path(path)
        if not path.exists():
            raise MissingWeights(f"actor weights {path} not found: run `hnrn train ddpg` or pass --weights-dir")
        with np.load(path) as data:
            return cls({k: data[k] for k in data.files})

    def save_npz(self, path) -> None:
        np.savez(path, **self._raw)

    @property
    def params(self) -> dict[str, np.ndarray]:
        return dict(self._raw)

    @property
    def input_dim(self) -> int:
        return int(self._w[0].shape[1])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        h = np.asarray(x, dtype=np.float64)
        if h.ndim == 1:
            h = h[None, :]
        if h.shape[1] != self.input_dim:
            raise ValueError(f"actor input must have {self.input_dim} columns, got {h.shape[1]}")
        layers = self._layers
        last = len(layers) - 1
        if h.shape[0] == 1:
            return self._one_row(h)
        for i, (wt, b) in enumerate(layers):
            h = h @ wt  # a new array: bias and activation go in place
            h += b
            if i == last:
                np.tanh(h, out=h)
            else:
                np.maximum(h, 0.0, out=h)
        return h

    def _one_row(self, h: np.ndarray) -> np.ndarray:
        """`__call__` for one (1, in) row (an agent process, every step), through 1-D vectors:
        `vector @ wt` is the same BLAS matrix-vector product as `(1, in) @ wt` (the same values
        bit for bit, tests/core/test_actor_one_row.py), with less of matmul's 2-D machinery:
        cold, as an agent runs it, ~155 -> ~130 us."""
        h = h.reshape(-1)
        layers = self._layers
        last = len(layers) - 1
        for i, (wt, b) in enumerate(layers):
            h = h @ wt
            h += b
            if i == last:
                np.tanh(h, out=h)
            else:
                np.maximum(h, 0.0, out=h)
        return h.reshape(1, -1)
