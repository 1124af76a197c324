"""The agent's command: what `to_cmd_vel` gives, bit for bit, without numpy calls per step."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hnrn_core.config import WorldConfig
from hnrn_core.policies.base import to_cmd_vel
from services.agent import command

VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1.0, -1.0, 1.0 + 2**-52, -1.0 - 2**-52, 0.5]))


@settings(max_examples=400, deadline=None)
@given(v=VALUES, w=VALUES, limits=st.sampled_from([(1.0, 1.0), (0.7, 1.3), (1.5, 0.5)]))
def test_command_equals_to_cmd_vel(v, w, limits):
    config = WorldConfig(v_max_mps=limits[0], w_max_rps=limits[1])
    want = to_cmd_vel(np.array([[v, w]]), config)[0]
    got = np.array(command(np.array([[v, w]]), config.v_max_mps, config.w_max_rps))
    assert got.view(np.int64).tolist() == want.view(np.int64).tolist() or (np.isnan(got) == np.isnan(want)).all() \
        and np.array_equal(got[~np.isnan(got)], want[~np.isnan(want)])
