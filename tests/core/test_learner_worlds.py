"""A fleet's learner with worlds of its own (`WithLearnerWorlds`): its worlds act with the
trainer's current actor and add their rows after the fleet's each step, while the fleet keeps
its checked actor, its publication check and its lag; their scenario seeds are not the fleet's."""

from __future__ import annotations

import numpy as np

from hnrn_core.training import samplers
from hnrn_core.training.ddpg_loop import Trainer, TrainConfig
from hnrn_core.training.samplers import WithLearnerWorlds
from hnrn_core.training.transitions import Transition, episode_seed, train_seed_base


class _Fleet:
    """What the learner sees of a fleet: one marker row per step, and a record of what it was told."""

    def __init__(self, trainer, worlds=("w0", "w1")):
        self.trainer, self.worlds = trainer, list(worlds)
        self.behaviour_updates, self.world_episodes = 0, [0] * len(self.worlds)
        self.told = []

    def step(self):
        dim = self.trainer.agent.buffer.obs.shape[1]  # what the critic sees
        self.trainer.agent.add(Transition(np.full((1, dim), 7.0, np.float32), np.zeros((1, 2), np.float32),
                                          np.array([-1.0], np.float32), np.zeros((1, dim), np.float32),
                                          np.zeros(1, bool), np.zeros(1, bool)))
        return -1.0

    def set_actor(self, params, updates):
        self.told.append(("set_actor", updates))

    def offer(self, params, updates):
        self.told.append(("offer", updates))

    def reset(self):
        pass

    def stats(self):
        return {"fleet": {"worlds": self.worlds}}

    def close(self):
        self.told.append(("close", None))


def _trainer(tmp_path, learner_worlds=1):
    cfg = TrainConfig(seed=3, updates=10, worlds=2, scenario_mix=("random-4", "ring-4"), behaviour="actor",
                      eval_every=0)
    made = {}

    def make(trainer):
        made["fleet"] = _Fleet(trainer)
        return WithLearnerWorlds(trainer, made["fleet"], learner_worlds)

    return Trainer(cfg, None, tmp_path, sampler=make), made["fleet"]


def test_learner_worlds_act_with_the_trainers_actor_and_the_fleet_keeps_its_checked_one(tmp_path):
    trainer, fleet = _trainer(tmp_path)
    params = {k: v + 0.5 for k, v in trainer.agent.actor_params().items()}
    trainer.sampler.set_actor(params, 123)
    own = trainer.sampler.own
    assert own.behaviour_updates == 123
    for k, v in params.items():
        np.testing.assert_array_equal(own.slots[0]["policy"].actor.params[k], v)
    trainer.sampler.offer(params, 123)
    trainer.sampler.close()
    assert fleet.told == [("offer", 123), ("close", None)]  # set_actor never reached the fleet
    fleet.behaviour_updates = 40
    assert trainer.sampler.behaviour_updates == 40  # the anchor's lag is the fleet's


def test_learner_worlds_add_their_rows_after_the_fleets_each_step(tmp_path):
    trainer, fleet = _trainer(tmp_path)
    buf = trainer.agent.buffer
    for _ in range(3):
        start = buf.added
        trainer.sampler.step()
        # the fleet's marker row first, then one row per robot the learner's world moved
        assert buf.added - start == 1 + 4
        assert np.all(buf.obs[start] == 7.0)
        assert not np.any(buf.obs[start + 1: buf.added] == 7.0)
    assert trainer.sampler.stats()["fleet"]["learner_worlds"]["rows"] == 3 * 4


def test_learner_world_seeds_are_numbered_after_the_fleets(tmp_path, monkeypatch):
    seen = []
    real = samplers.training_scenario
    monkeypatch.setattr(samplers, "training_scenario", lambda name, seed: seen.append(seed) or real(name, seed))
    trainer, fleet = _trainer(tmp_path, learner_worlds=2)
    base = train_seed_base(3)
    assert seen == [episode_seed(base, 2, 0), episode_seed(base, 3, 0)]
    fleet_seeds = {episode_seed(base, k, e) for k in range(len(fleet.worlds)) for e in range(1000)}
    assert not fleet_seeds & set(seen)


def test_a_resumed_run_gives_its_learner_worlds_new_scenario_seeds(tmp_path, monkeypatch):
    seen = []
    real = samplers.training_scenario
    monkeypatch.setattr(samplers, "training_scenario", lambda name, seed: seen.append(seed) or real(name, seed))
    trainer, _ = _trainer(tmp_path)
    trainer.sampler.own.world_episodes[0] = 5  # as after five layouts of the learner's world
    trainer.checkpoint(wall_s=1.0)
    first_run = set(seen)
    seen.clear()
    resumed, _ = _trainer(tmp_path)
    seen.clear()  # the fresh sampler's own first layout; what counts is the one after resume()
    assert resumed.resume()
    base = train_seed_base(3)
    assert seen == [episode_seed(base, 2, 5)]
    assert not first_run & set(seen)
