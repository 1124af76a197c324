"""Actor weight updates: only an intact, newer, same-layout, finite update is swapped in."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from services.weights_verify import WeightsGate, check_weights, params_sha256


def _params(seed=0):
    rng = np.random.default_rng(seed)
    return {"w0": rng.standard_normal((8, 4)).astype(np.float32), "b0": np.zeros(4, np.float32)}


def test_digest_is_canonical_and_layout_sensitive():
    p = _params()
    assert params_sha256(p) == params_sha256(dict(reversed(list(p.items()))))
    assert params_sha256(p) == params_sha256({k: v.copy(order="F") for k, v in p.items()})
    assert params_sha256(p) != params_sha256({"w0": p["w0"].reshape(4, 8), "b0": p["b0"]})
    assert params_sha256(p) != params_sha256({"w0": p["w0"], "b1": p["b0"]})
    assert params_sha256(p) != params_sha256({k: v.astype(np.float64) for k, v in p.items()})


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["w0", "b0"]), st.integers(0, 10**6), st.integers(1, 255))
def test_any_flipped_byte_is_rejected(name, pos, xor):
    p = _params()
    digest = params_sha256(p)
    raw = bytearray(p[name].tobytes())
    raw[pos % len(raw)] ^= xor
    bad = dict(p, **{name: np.frombuffer(bytes(raw), np.float32).reshape(p[name].shape)})
    gate = WeightsGate(reference=_params(), version=0)
    assert gate.offer(bad, 1, digest) is not None
    assert gate.rejected == {"hash": 1} and gate.version == 0


def test_gate_accepts_newer_rejects_stale_layout_nonfinite():
    gate = WeightsGate()
    p1, p2 = _params(1), _params(2)
    assert gate.offer(p1, 3, params_sha256(p1)) is None and gate.version == 3
    assert "stale" in gate.offer(p2, 3, params_sha256(p2))
    assert "stale" in gate.offer(p2, 2, params_sha256(p2))
    wide = {"w0": np.zeros((9, 4), np.float32), "b0": np.zeros(4, np.float32)}
    assert "layout" in gate.offer(wide, 4, params_sha256(wide))
    nan = dict(p2, b0=np.array([0, np.nan, 0, 0], np.float32))
    assert "nonfinite" in gate.offer(nan, 4, params_sha256(nan))
    assert "version" in gate.offer(p2, -1, params_sha256(p2))
    assert gate.offer(p2, 4, params_sha256(p2).upper()) is None and gate.version == 4
    assert gate.rejected == {"stale": 2, "layout": 1, "nonfinite": 1, "version": 1} and gate.accepted == 2
    np.testing.assert_array_equal(gate.reference["w0"], p2["w0"])


def test_check_weights_raises_with_reason():
    p = _params()
    try:
        check_weights(p, 1, "0" * 64, None, None)
    except ValueError as exc:
        assert exc.reason == "hash" and "sha256" in str(exc)
    else:
        raise AssertionError("a wrong digest must be rejected")
