"""The actor's one-row form (an agent process) against its batch form: bit for bit what the
(1, in) matrix products give, and a row of a batch to 1e-12 (BLAS rounds a (1, in) product and
a row of an (N, in) one differently); the pooling's skipped division by 1.0 changes no bit."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core.policies.numpy_actor import NumpyActor, actor_input


def actor(seed: int, sizes=(60, 128, 128, 2)) -> NumpyActor:
    rng = np.random.default_rng(seed)
    p = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        p[f"w{i}"] = (rng.standard_normal((b, a)) / np.sqrt(a)).astype(np.float32)
        p[f"b{i}"] = (rng.standard_normal(b) * 0.1).astype(np.float32)
    return NumpyActor(p)


def batch_form(act: NumpyActor, x: np.ndarray) -> np.ndarray:
    """`__call__`'s loop over (N, .) arrays, as it runs for N > 1."""
    h = np.asarray(x, np.float64)
    for i, (wt, b) in enumerate(act._layers):
        h = h @ wt
        h += b
        np.tanh(h, out=h) if i == len(act._layers) - 1 else np.maximum(h, 0.0, out=h)
    return h


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 40), plus=st.booleans())
def test_one_row_equals_the_matrix_form_bit_for_bit_and_batch_rows_to_1e12(seed, n, plus):
    act = actor(seed % 7, (64, 96, 96, 2) if plus else (60, 128, 128, 2))
    x = np.random.default_rng(seed).random((n, act.input_dim)).astype(np.float32)
    rows = [act(x[i:i + 1]) for i in range(n)]
    for i, r in enumerate(rows):
        assert r.shape == (1, 2) and r.tobytes() == batch_form(act, x[i:i + 1]).tobytes()
        assert act(x[i]).tobytes() == r.tobytes()  # a 1-D input is one row
    np.testing.assert_allclose(np.concatenate(rows), act(x), rtol=0, atol=1e-12)
    assert x.dtype == np.float32 and act(x.astype(np.float64)[:1]).tobytes() == rows[0].tobytes()


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 10_000), r=st.sampled_from([1.0, 3.5, 0.5]), beams=st.sampled_from([60, 36]),
       special=st.booleans())
def test_pooling_is_clip_then_divide(seed, r, beams, special):
    rng = np.random.default_rng(seed)
    scan = rng.uniform(-0.5, 4.0, (3, 360))
    if special:
        scan[0, rng.integers(0, 360, 20)] = rng.choice([0.0, -0.0, np.inf, r, 1.0], 20)
    k = 360 // beams
    pooled = np.roll(scan, k // 2, axis=1).reshape(3, beams, k).min(axis=2)
    want = (np.clip(pooled, 0.0, r) / r).astype(np.float32)
    got = actor_input(scan, r, beams)
    assert got.tobytes() == want.tobytes()
    assert actor_input(scan[1], r, beams).tobytes() == want[1:2].tobytes()
