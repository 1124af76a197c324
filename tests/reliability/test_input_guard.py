"""InputGuard: counts and logs each kind once, floods are cut by a per-key token bucket."""

from __future__ import annotations

import numpy as np
import pytest

from services.input_guard import BadInput, InputGuard, check_vector


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_one_log_line_per_kind_then_periodic_summary():
    lines, clock = [], FakeClock()
    g = InputGuard("world", log=lines.append, clock=clock, log_every_s=10)
    for _ in range(1000):
        g.reject("nonfinite", "hnrn/w0/robot0/cmd_vel", "NaN")
    g.reject("size", "hnrn/w0/robot1/cmd_vel", "3 values")
    assert len(lines) == 2  # the first of each kind
    clock.t = 5.0
    g.reject("nonfinite", "k", "NaN")
    assert len(lines) == 2
    clock.t = 11.0
    g.reject("nonfinite", "k", "NaN")
    assert len(lines) == 3 and "1002" in lines[-1]
    assert g.snapshot()["rejected"] == {"nonfinite": 1002, "size": 1} and g.snapshot()["rejected_total"] == 1003


def test_flood_is_cut_per_key_and_recovers():
    clock = FakeClock()
    g = InputGuard("world", rate_hz=10, burst=5, log=lambda _: None, clock=clock)
    admitted = sum(g.admit("a") for _ in range(100))
    assert admitted == 5 and g.rejected["flood"] == 95
    assert g.admit("b")  # another sender is not starved
    clock.t = 1.0
    assert sum(g.admit("a") for _ in range(100)) == 5  # bucket refilled to its burst


@pytest.mark.parametrize("values,kind", [([1.0], "size"), ([1.0, np.nan], "nonfinite"), ([np.inf, 0], "nonfinite"),
                                         ([1e9, 0], "range"), ([1, 2, 3], "size")])
def test_check_vector_kinds(values, kind):
    with pytest.raises(BadInput) as err:
        check_vector(values, 2, 10.0, "cmd_vel")
    assert err.value.kind == kind


def test_check_vector_passes_good_values():
    np.testing.assert_array_equal(check_vector([0.5, -1.0], 2, 10.0, "cmd_vel"), [0.5, -1.0])
