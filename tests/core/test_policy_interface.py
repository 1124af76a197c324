"""Every method is a `PolicyBase`: the roll-out and an agent process call its hooks directly
(`set_scenario`, `set_actor_params`, `peek_actor_input`, ...), never look them up by name."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from hnrn_core.policies.base import ActorPolicy, Observation, Policy, PolicyBase
from hnrn_core.policies.registry import METHODS, make_policy

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_method_is_a_policy_base_with_its_hooks(name):
    policy = make_policy(name)
    assert isinstance(policy, PolicyBase) and isinstance(policy, Policy)
    policy.reset(1, 0)
    obs = Observation(scan=np.full((1, 360), 3.5), pose=np.zeros((1, 3)), velocity=np.zeros((1, 2)),
                      goal=np.array([[2.0, 0.0]]), radius=np.array([0.2]), active=np.array([True]))
    assert policy.act(obs).shape == (1, 2)
    assert policy.peek_actor_input(obs).ndim == 2
    assert policy.takes_actor_updates == isinstance(policy, ActorPolicy)


def test_a_policy_without_an_actor_refuses_actor_weights():
    policy = make_policy("orca-tuned")
    assert not policy.takes_actor_updates and policy.actor is None
    with pytest.raises(TypeError, match="no actor"):
        policy.set_actor_params({}, 1)


def test_an_actor_policy_swaps_its_actor():
    policy = make_policy("hnrn")
    params = {k: np.zeros_like(v) for k, v in policy.actor.params.items()}
    policy.set_actor_params(params, 7)
    assert policy.actor_version == 7 and all(not v.any() for v in policy.actor.params.values())


def test_no_code_looks_up_a_policy_hook_by_name():
    pattern = re.compile(r"(getattr|hasattr)\((self\.)?(policy|student|expert|pol)\b")
    found = [f"{p.relative_to(ROOT)}:{i}" for d in ("hnrn_core", "services", "tools", "deploy")
             for p in sorted((ROOT / d).rglob("*.py"))
             for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert found == []
