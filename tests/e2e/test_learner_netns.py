"""The learner on another host, on one machine: `hnrn serve learner` in its own network
namespace, joined to the fleet (router, world, agents in the root namespace) by one veth pair."""

from __future__ import annotations

import subprocess

import pytest

from hnrn_core.errors import UserError


def _netns_or_skip() -> None:
    from deploy.security.netns_harness import netns_unavailable

    why = netns_unavailable()
    if why:
        pytest.skip(f"network namespaces unavailable: {why}")


def _exists(ns) -> tuple[bool, bool]:
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
    link = subprocess.run(["ip", "link", "show", ns.outer], capture_output=True, text=True).returncode == 0
    return ns.name in names, link


def test_namespace_and_veth_are_deleted_even_when_the_run_fails():
    _netns_or_skip()
    from deploy.netns_learner import LearnerNetns

    ns = LearnerNetns(subnet="10.201.0", tag="t1")
    with pytest.raises(RuntimeError, match="boom"):
        with ns:
            assert _exists(ns) == (True, True)
            raise RuntimeError("boom")
    assert _exists(ns) == (False, False)


def test_no_namespaces_is_one_clear_error(monkeypatch):
    import deploy.security.netns_harness as harness
    from deploy.netns_learner import LearnerNetns

    monkeypatch.setattr(harness, "netns_unavailable", lambda: "`ip netns add` is not permitted here; run as root")
    with pytest.raises(UserError, match="not permitted here; run as root .sudo .*another host"):
        with LearnerNetns(subnet="10.201.0", tag="t2"):
            pass


@pytest.mark.slow
def test_learner_in_a_namespace_trains_on_the_fleet_and_agents_swap_its_actor(tmp_path):
    _netns_or_skip()
    from deploy.netns_learner import LearnerNetns, run_once

    with LearnerNetns(subnet="10.202.0", tag="t3") as ns:
        # ends as soon as an agent outside answers with an actor the learner inside published
        r = run_once("netns", 150, ns=ns, log_dir=tmp_path, learning_starts=200, publish_every_s=0.5,
                     stop_when_swapped=True)
    assert _exists(ns) == (False, False)
    assert r["learner_endpoint"].startswith("tcp/10.202.0.1:")
    assert r["rows"] >= 200 and r["updates"] > 0 and r["rejected"] == {}, r  # experience came in over the veth
    assert r["weights_published"] >= 1 and r["actors_reached_fleet_side"] >= 1, r  # and actors went out
    assert r["agents_swapped"] >= 1 and r["latest_version_run"] >= 1 and r["watch_errors"] == 0, r
