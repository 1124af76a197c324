"""An agent's first step imports nothing: every module it needs is loaded at start, when the
process is still alone. (numpy 2's np.unique imports numpy.ma on first use; the speed guard's
first call used it, so each of 32 agents paid ~9 ms of imports and a round of garbage
collections inside its first steps, which the bench's CPU-per-step figures carried.)"""

import json
import subprocess
import sys

SCRIPT = r"""
import json, sys
import numpy as np
from services import agent as A, messages as msg
from hnrn_core.policies.base import Observation
from hnrn_core.policies.registry import make_policy

policies = {name: make_policy(name) for name in sys.argv[1:]}
payload = msg.encode_state_values(1, 0, 0, "robot0", 0.1, 0.2, 0.3, 0.0, 0.0, 1.0, 1.0, 0.225, 0, 3.5, False, 7,
                                  0.0, 0.0, np.linspace(0.2, 3.5, 360))
before = set(sys.modules)
for p in policies.values():
    s = msg.decode_state(payload, "hnrn/w0/robot0/state", robot="robot0", n_beams=360)
    p.reset(1, A.robot_seed(s.seed, 0))
    o = Observation(scan=s.ranges[None, :], pose=np.array([[s.x, s.y, s.yaw]]), velocity=np.array([[s.v_mps, s.w_rps]]),
                    goal=np.array([[s.goal_x, s.goal_y]]), radius=np.array([s.radius_m]), active=np.array([s.active]),
                    range_max_m=s.range_max_m)
    v, w = A.command(p.act(o), 1.0, 1.0)
    msg.encode_cmd_vel(msg.CmdVel(1, 0, 0, "robot0", v, w, 0, 0))
print(json.dumps(sorted(set(sys.modules) - before)))
"""


def test_the_first_step_of_an_hnrn_agent_imports_no_module():
    out = subprocess.run([sys.executable, "-c", SCRIPT, "hnrn", "hnrn-plus", "hnrn-paper"], capture_output=True,
                         text=True, timeout=120, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
