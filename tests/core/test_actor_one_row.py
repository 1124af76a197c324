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


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 10_000), r=st.sampled_from([1.0, 3.5, 0.5, 0.12]), beams=st.sampled_from([60, 36, 120, 360]),
       special=st.sampled_from(["none", "ties", "nonfinite"]))
def test_pooling_is_clip_then_divide_for_batches_and_single_rows(seed, r, beams, special):
    """Batches and single rows against np.clip(min-pool) / r, bit for bit (the division by 1.0
    skipped): negatives, beyond-range values, signed zeros, ties at 0 and r, NaN and inf."""
    rng = np.random.default_rng(seed)
    scan = rng.uniform(-0.5, 4.0, (4, 360))
    scan[2:] = rng.uniform(1e-3, 4.0, (2, 360))  # positive rows
    if special == "ties":
        scan[:2, rng.integers(0, 360, 200)] = rng.choice([0.0, -0.0, r, 1.0, 3.5, np.nextafter(r, 0)], (2, 200))
        scan[1] = rng.choice([0.0, -0.0], 360)
        scan[2:, rng.integers(0, 360, 200)] = rng.choice([r, 1.0, 3.5, np.nextafter(r, 0), np.nextafter(r, 9)], (2, 200))
    elif special == "nonfinite":
        scan[:, rng.integers(0, 360, 5)] = rng.choice([np.inf, -np.inf, np.nan], (4, 5))
        scan[3, :] = 1.0
        scan[3, 7] = 1e308
        scan[3, 8] = 1e308  # a finite scan whose sum overflows
    k = 360 // beams
    pooled = np.roll(scan, k // 2, axis=1).reshape(4, beams, k).min(axis=2)
    want = (np.clip(pooled, 0.0, r) / r).astype(np.float32)
    assert actor_input(scan, r, beams).tobytes() == want.tobytes()
    for i in range(4):
        got = actor_input(scan[i:i + 1], r, beams)
        assert got.shape == (1, beams) and got.dtype == np.float32
        assert got.tobytes() == want[i:i + 1].tobytes(), i
        assert actor_input(scan[i], r, beams).tobytes() == want[i:i + 1].tobytes()


def test_one_row_pooling_of_an_agent_scan():
    """A real layout: 360 beams in [0.12, 3.5] m, the actor's 60 sectors and the hazard's 36."""
    from hnrn_core.policies.hazard import hazard_features
    scan = np.random.default_rng(1).uniform(0.12, 3.5, (1, 360))
    scan[0, 100:110] = 0.3
    x = actor_input(scan, 3.5)
    assert x.tobytes() == (np.clip(np.roll(scan, 3, 1).reshape(60, 6).min(1), 0, 3.5) / 3.5).astype(np.float32)[None].tobytes()
    f = hazard_features(scan, 3.5, 36, 1.0)
    assert f.dtype == np.float64 and f.tobytes() == np.clip(np.roll(scan, 5, 1).reshape(36, 10).min(1), 0, 1.0).astype(np.float32).astype(np.float64)[None].tobytes()
