"""The fleet sampler's order and its publication rule, without Zenoh: rows reach the trainer
step after step, robots in index order, whatever order their messages came in; an actor goes
out only when it beats the one the agents run on an evaluation of both on the same fresh seeds."""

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
        from hnrn_core.training.ddpg_loop import Trainer

        self.agent = _Agent()
        self.eval_fn = None
        self.lines = []
        self.best, self.best_key = (-1.0, -1), (-1.0, -1.0)
        self.keep_best = Trainer.keep_best.__get__(self)  # the trainer's own

    def log_line(self, row):
        self.lines.append(row)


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


def _actor(quality: float) -> dict:
    # an actor whose "quality" the test's evaluation reads from its bias
    return {"w0": np.ones((2, 3), np.float32), "b0": np.full(2, quality, np.float32)}


def _checking_sampler(tmp_path, scores):
    """A started sampler whose trainer evaluates an actor of quality q on seed s as scores(q, s);
    returns (sampler, the evaluations made: (quality, seed))."""
    calls = []

    def evaluate(actor, seed):
        q = float(actor.params["b0"][0])
        calls.append((q, seed))
        return scores(q, seed)

    t = _Trainer()
    t.eval_fn, t.run_dir = evaluate, tmp_path
    s = _sampler(t)
    s.pubs = {"w0": _Pub()}
    s.running = _actor(0.5)
    return s, calls


def test_the_candidate_and_the_running_actor_are_checked_on_the_same_fresh_seeds(tmp_path):
    from services.fleet_sampler import CHECK_SEED

    s, calls = _checking_sampler(tmp_path, lambda q, seed: {"success_rate": 0.4, "robot_success_rate": q})
    s.offer(_actor(0.625), 4000)
    s.offer(_actor(0.75), 8000)
    assert calls == [(0.625, CHECK_SEED + 4000), (0.5, CHECK_SEED + 4000),
                     (0.75, CHECK_SEED + 8000), (0.625, CHECK_SEED + 8000)]
    assert CHECK_SEED + 4000 > 10_000 + 10**5  # never the periodic evaluation's seeds (10 000 on)


def test_an_actor_goes_out_only_when_it_beats_the_running_one_and_then_runs(tmp_path):
    # success first, then the share of robots home; the running actor is re-evaluated each time
    s, _ = _checking_sampler(tmp_path, lambda q, seed: {"success_rate": np.floor(q * 4) / 4, "robot_success_rate": q})
    s.offer(_actor(0.5), 100)      # a tie does not beat it
    s.offer(_actor(0.375), 200)    # worse
    assert s.pubs["w0"].sent == []
    s.offer(_actor(0.5625), 300)   # the same success, more robots home
    s.offer(_actor(0.53125), 400)  # now worse than the running 0.5625
    s.offer(_actor(0.875), 500)
    sent = s.pubs["w0"].sent
    assert [w.version for w in sent] == [1, 2] and [w.updates for w in sent] == [300, 500]
    assert float(s.running["b0"][0]) == 0.875
    assert [c["published"] for c in s.checks] == [False, False, True, False, True]
    assert s.trainer.lines == [{"publication_check": c} for c in s.checks]  # each check is a log line
    # a resumed run's agents start with the actor they ran
    from hnrn_core.policies.numpy_actor import NumpyActor

    assert float(NumpyActor.from_npz(tmp_path / "actor_fleet.npz").params["b0"][0]) == 0.875
    # the run's best is the actor the agents run, with the key it won its check with
    assert float(NumpyActor.from_npz(tmp_path / "actor_best.npz").params["b0"][0]) == 0.875
    assert s.trainer.best == (0.75, 500) and s.trainer.best_key == (0.75, 0.875)
    assert s.behaviour_updates == 500  # the anchor's lag counts from the published actor


def test_a_fleet_is_not_offered_an_actor_without_an_evaluation(tmp_path):
    s, calls = _checking_sampler(tmp_path, lambda q, seed: {"success_rate": 1.0, "robot_success_rate": 1.0})
    s.trainer.eval_fn = None
    s.offer(_actor(0.9), 100)
    assert calls == [] and s.pubs["w0"].sent == [] and s.checks == []


def test_fleet_worlds_cycle_through_every_layout_of_the_mix_largest_together():
    from dataclasses import replace

    from deploy.train_distributed import world_layouts
    from hnrn_core.training.ddpg_loop import TrainConfig

    cfg = replace(TrainConfig(), scenario_mix=("ring-2", "random-20", "ring-12", "parked-8", "random-32"))
    # sorted largest first and cut where the robot totals are most even: 32 and 42 robots (not 52 and 22)
    assert world_layouts(cfg, 2) == ["random-32", "random-20,ring-12,parked-8,ring-2"]
    assert world_layouts(cfg, 1) == ["random-32,random-20,ring-12,parked-8,ring-2"]
    # each layout in exactly one world, for every world count up to the mix's length
    for w in range(1, 6):
        cycles = [c.split(",") for c in world_layouts(cfg, w)]
        assert len(cycles) == w and sorted(sum(cycles, [])) == sorted(cfg.scenario_mix)
    assert world_layouts(cfg, 7) == ["random-32", "random-20", "ring-12", "parked-8", "ring-2", "random-32", "random-20"]
    # among equally even cuts, the one with fewer agent processes (the sum of each world's largest)
    even = replace(cfg, scenario_mix=("ring-4", "ring-4", "ring-8"))
    assert world_layouts(even, 2) == ["ring-8", "ring-4,ring-4"]
