"""Back-pressure from the learner (services/pacing.py), without Zenoh: a paced world goes on while
within its lead, waits when one more tick would put it too far ahead, resumes on the learner's
consumed message, and ends with a clear error when the learner's token goes away while it waits.
The fleet sampler publishes what it handed to the trainer after each trainer step."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from hnrn_core.errors import UserError
from services import messages as msg
from services.fleet_sampler import FleetSampler
from services.pacing import MIN_LEAD_STEPS, LearnerGone, Pacer
from services.world_config import WorldServiceConfig, check_config

DT = 0.1
KEY = msg.consumed_key("w0")


def consumed(tick: int, world: str = "w0") -> bytes:
    return msg.encode_consumed(msg.Consumed(msg.stamp_ns(tick, DT), tick, 0, world))


def pacer(lead: int = 4) -> Pacer:
    p = Pacer("w0", lead, DT)
    p.set_learner(True)
    return p


class Waiter:
    """`pacer.wait(tick)` in a thread: `done` is set when it returns or raises (`error`)."""

    def __init__(self, p: Pacer, tick: int, stop: threading.Event | None = None):
        self.done, self.error = threading.Event(), None
        self.stop = stop or threading.Event()

        def body():
            try:
                p.wait(tick, self.stop, poll_s=0.05)
            except BaseException as exc:
                self.error = exc
            self.done.set()

        self.thread = threading.Thread(target=body, daemon=True)
        self.thread.start()


def test_a_world_within_its_lead_goes_on_one_too_far_ahead_waits_and_resumes_on_the_message():
    p, stop = pacer(4), threading.Event()
    for tick in range(4):  # nothing consumed yet (tick -1): ticks 0..3 are within 4
        p.wait(tick, stop)
    assert p.waits == 0
    w = Waiter(p, 4)
    assert not w.done.wait(0.3), "tick 4 would be 5 ahead of what the learner took"
    p.on_consumed(consumed(0), KEY)
    assert w.done.wait(5.0) and w.error is None
    assert p.waits == 1 and p.waited_s > 0
    assert p.lead_max == 4 and p.stats()["paced_ticks"] == 1 and p.stats()["lead_max"] == 4
    # a learner two ticks further lets two more out, not three
    p.on_consumed(consumed(2), KEY)
    p.wait(5, stop)
    p.wait(6, stop)
    w = Waiter(p, 7)
    assert not w.done.wait(0.3)
    p.on_consumed(consumed(3), KEY)
    assert w.done.wait(5.0) and w.error is None and p.lead_max == 4


def test_the_learner_gone_while_the_world_waits_ends_it_with_a_clear_error():
    p = pacer(4)
    for tick in range(4):
        p.wait(tick, threading.Event())
    w = Waiter(p, 4)
    assert not w.done.wait(0.2)
    p.set_learner(False)
    assert w.done.wait(5.0)
    assert isinstance(w.error, LearnerGone) and isinstance(w.error, UserError)
    text = str(w.error)
    assert "\n" not in text and "world w0" in text and "learner's liveliness token is gone" in text


def test_a_gone_learner_does_not_stop_a_world_that_need_not_wait():
    p = Pacer("w0", 4, DT)  # the learner never seen
    p.wait(0, threading.Event())
    with pytest.raises(LearnerGone):
        p.wait(4, threading.Event())


def test_a_stop_ends_the_wait_and_is_not_counted_as_a_lead():
    p = pacer(4)
    for tick in range(4):
        p.wait(tick, threading.Event())
    w = Waiter(p, 4)
    assert not w.done.wait(0.2)
    w.stop.set()
    assert w.done.wait(5.0) and w.error is None and p.lead_max == 4


def test_consumed_messages_the_world_cannot_have_produced_are_refused():
    p = pacer(4)
    for tick in range(3):
        p.wait(tick, threading.Event())
    with pytest.raises(msg.DecodeError) as info:
        p.on_consumed(consumed(3), KEY)  # not published yet
    assert info.value.reason == "range"
    off_grid = msg.encode_consumed(msg.Consumed(msg.stamp_ns(2, DT) + 1, 2, 0, "w0"))
    with pytest.raises(msg.DecodeError) as info:
        p.on_consumed(off_grid, KEY)
    assert info.value.reason == "range"
    with pytest.raises(msg.DecodeError) as info:
        p.on_consumed(consumed(1, world="w1"), KEY)
    assert info.value.reason == "wrong_key"
    p.on_consumed(consumed(2), KEY)
    p.on_consumed(consumed(1), KEY)  # an older one never takes the learner back
    assert p.consumed == 2


def test_the_lead_has_a_floor_and_pacing_is_lockstep_with_the_learner_only():
    with pytest.raises(UserError):
        Pacer("w0", MIN_LEAD_STEPS - 1, DT)
    ok = WorldServiceConfig(scenario="circle-2", pace_by_learner=True, wait_for=["learner"])
    check_config(ok)
    for bad, words in [({"mode": "realtime"}, "lockstep"), ({"wait_for": []}, "--wait-for learner"),
                       ({"max_lead_steps": MIN_LEAD_STEPS - 1}, "--max-lead-steps")]:
        with pytest.raises(UserError, match=words):
            check_config(WorldServiceConfig(**{**ok.__dict__, **bad}))


# --- the learner's side -------------------------------------------------------------------------

class _Agent:
    obs_dim = 3
    updates = 7

    def add(self, rows):
        pass


class _Trainer:
    agent = _Agent()
    eval_fn = None


class _Pub:
    def __init__(self):
        self.sent = []

    def put(self, payload, attachment=None):
        self.sent.append(msg.decode_consumed(payload, KEY))


def _exp(episode: int, step: int, tick: int, robot: int) -> msg.Experience:
    return msg.Experience(msg.stamp_ns(tick, DT), step, episode, f"robot{robot}", "w0", 0,
                          obs=np.zeros((1, 3), np.float32), action=np.zeros((1, 2), np.float32),
                          reward=np.zeros(1, np.float32), next_obs=np.zeros((1, 3), np.float32),
                          terminated=np.zeros(1, bool), truncated=np.zeros(1, bool))


def test_the_sampler_publishes_the_last_step_it_handed_to_the_trainer_and_measures_the_lead():
    s = FleetSampler(_Trainer(), ["w0"], start=lambda p: "", alive=lambda: True, stop=lambda: None, quiet_s=60)
    s.session = object()  # started: no Zenoh in this test
    s.consumed_pubs = {"w0": _Pub()}
    # episode 0: steps 1..3 at ticks 1..3; episode 1 starts at tick 5 (tick 4 is episode 0's final state)
    for episode, step, tick in [(0, 1, 1), (0, 2, 2), (0, 3, 3), (0, 4, 4), (1, 1, 6)]:
        for robot in (0, 1):
            s.inbox.put(("w0", robot, _exp(episode, step, tick, robot)))
    s.step()
    sent = s.consumed_pubs["w0"].sent
    assert [(c.episode, c.step, c.stamp_ns, c.rows, c.updates) for c in sent] == [(0, 1, msg.stamp_ns(1, DT), 2, 7)]
    s.step()
    s.step()
    assert [(c.episode, c.step) for c in sent] == [(0, 1), (0, 2), (0, 3)] and sent[-1].rows == 6
    # the newest row (tick 6) came while nothing was consumed (tick -1): 7 ahead
    assert s.stats()["fleet"]["lead_max"] == {"w0": 7}
