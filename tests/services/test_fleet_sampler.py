"""The fleet sampler's order and its publication rule, without Zenoh: rows reach the trainer
step after step, robots in index order, whatever order their messages came in; an actor goes
out only when its evaluation beats the one the agents run."""

from __future__ import annotations

import numpy as np

from services import messages as msg
from services.fleet_sampler import FleetSampler


class _Agent:
    obs_dim = 3
    updates = 0

    def __init__(self):
        self.rows = []

    def add(self, rows):
        self.rows.append((float(rows.obs[0, 0]), float(rows.reward[0])))


class _Trainer:
    def __init__(self):
        self.agent = _Agent()
        self.eval_fn = None


class _Pub:
    def __init__(self):
        self.sent = []

    def put(self, payload):
        self.sent.append(msg.decode_actor(payload, "hnrn/w0/learner/actor"))


def _exp(episode, step, robot):
    tag = 1000.0 * episode + 10.0 * step + robot  # says where the row came from
    return msg.Experience(0, step, episode, f"robot{robot}", "w0", 0, obs=np.full((1, 3), tag, np.float32),
                          action=np.zeros((1, 2), np.float32), reward=np.array([tag], np.float32),
                          next_obs=np.zeros((1, 3), np.float32), terminated=np.zeros(1, bool), truncated=np.zeros(1, bool))


def _sampler(trainer):
    s = FleetSampler(trainer, ["w0"], start=lambda p: "", alive=lambda: True, stop=lambda: None, quiet_s=0.05)
    s.session = object()  # started: no Zenoh in this test
    return s


def test_rows_go_out_step_by_step_robots_in_index_order():
    t = _Trainer()
    s = _sampler(t)
    # robot 2's row of step 1 comes after robot 0's of step 2; episode 1 follows episode 0's step 2
    arrivals = [(0, 1, 1), (0, 1, 0), (0, 2, 0), (0, 1, 2), (0, 2, 2), (0, 2, 1), (1, 1, 0), (1, 1, 1), (1, 2, 1), (1, 2, 0)]
    for ep, step, robot in arrivals:
        s.inbox.put(("w0", robot, _exp(ep, step, robot)))
    for _ in range(3):  # steps (0,1), (0,2), (1,1) are released by later steps; (1,2) once w0 is quiet
        s.step()
    s.step()
    tags = [obs for obs, _ in t.agent.rows]
    assert tags == [10, 11, 12, 20, 21, 22, 1010, 1011, 1020, 1021]
    assert s.late_rows == 0 and s.rows == 10


def test_a_late_row_is_learned_from_and_counted():
    t = _Trainer()
    s = _sampler(t)
    for ep, step, robot in [(0, 1, 0), (0, 2, 0), (0, 3, 0), (0, 1, 1)]:
        s.inbox.put(("w0", robot, _exp(ep, step, robot)))
    s.step()
    s.step()
    assert s.late_rows == 1 and sorted(obs for obs, _ in t.agent.rows) == [10, 11]


def test_only_a_better_actor_is_published():
    t = _Trainer()
    s = FleetSampler(t, ["w0"], start=lambda p: "", alive=lambda: True, stop=lambda: None)
    params = {"w0": np.ones((2, 3), np.float32), "b0": np.zeros(2, np.float32)}
    s.offer_best(params, (0.4, 0.7), 0)  # before the fleet starts: the agents' first actor
    s.session = object()
    s.pubs = {"w0": _Pub()}
    s.offer_best(params, (0.4, 0.7), 100)  # a tie does not beat it
    s.offer_best(params, (0.2, 0.9), 200)
    assert s.pubs["w0"].sent == []
    s.offer_best(params, (0.4, 0.8), 300)
    s.offer_best(params, (0.6, 0.8), 400)
    sent = s.pubs["w0"].sent
    assert [w.version for w in sent] == [1, 2] and [w.updates for w in sent] == [300, 400]
    assert s.published_key == (0.6, 0.8)
