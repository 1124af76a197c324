"""An agent whose robot has finished (arrived, collided, lost) still answers every step, with
(0, 0), but does not run its policy for it: the world ignores that command anyway."""

from __future__ import annotations

import threading

import numpy as np

from hnrn_core.policies.registry import make_policy
from services import messages as msg
from services.agent import Agent, AgentConfig


class _Pub:
    def __init__(self):
        self.sent: list[msg.CmdVel] = []

    def put(self, payload, attachment=None):
        self.sent.append(msg.decode_cmd_vel(payload, "hnrn/w0/robot0/cmd_vel", robot="robot0"))


class _Offline(Agent):
    """An Agent without a Zenoh session: its command publisher records what it would send."""

    def _declare(self) -> None:
        self.cmd_pub = _Pub()
        self.exp_pub = None


class _Counting:
    def __init__(self, policy):
        self.policy, self.calls = policy, 0

    def __getattr__(self, name):
        return getattr(self.policy, name)

    def act(self, obs):
        self.calls += 1
        return self.policy.act(obs)


def _state(step: int, status: int) -> msg.RobotState:
    payload = msg.encode_state_values(step * 100_000_000, step, 0, "robot0", 0.1, 0.2, 0.3, 0.0, 0.0, 1.0, 1.0, 0.225,
                                      status, 3.5, False, 7, 0.0, 0.0, np.linspace(0.2, 3.5, 360))
    return msg.decode_state(payload, "hnrn/w0/robot0/state", robot="robot0", n_beams=360)


def test_a_finished_robot_is_answered_with_zero_and_its_policy_is_not_run():
    policy = _Counting(make_policy("hnrn"))
    agent = _Offline(AgentConfig(robot="robot0"), None, threading.Event(), policy)
    agent._act(_state(0, msg.STATUS_ACTIVE))
    assert policy.calls == 1 and (agent.cmd_pub.sent[-1].v_mps, agent.cmd_pub.sent[-1].w_rps) != (0.0, 0.0)
    for step, status in ((1, msg.STATUS_ARRIVED), (2, msg.STATUS_ARRIVED), (3, msg.STATUS_COLLIDED), (4, msg.STATUS_LOST)):
        agent._act(_state(step, status))
        cmd = agent.cmd_pub.sent[-1]
        assert (cmd.step, cmd.v_mps, cmd.w_rps) == (step, 0.0, 0.0)
    assert policy.calls == 1
    assert agent.steps_answered == 5
