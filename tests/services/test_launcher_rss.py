"""The launcher's agent RSS figure: a few agents read per pass, in turn, the maximum kept."""

import os

import pytest

from deploy import launch


@pytest.fixture
def fake_rss(monkeypatch):
    sizes = {pid: float(pid) for pid in range(1, 11)}  # pid k uses k MB
    reads = []

    def rss_mb(pid):
        reads.append(pid)
        return sizes.get(pid)

    monkeypatch.setattr(launch, "rss_mb", rss_mb)
    return sizes, reads


def test_every_agent_is_read_once_per_round_and_the_largest_kept(fake_rss):
    _, reads = fake_rss
    rss = launch.AgentRss(per_call=4)
    pids = list(range(1, 11))
    rss.sample(pids)
    assert reads == [1, 2, 3, 4] and rss.max_mb == 4.0
    rss.sample(pids)
    rss.sample(pids)  # the last two of the ten
    assert reads == pids and rss.max_mb == 10.0
    rss.sample(pids)  # a new round from the first
    assert reads[-4:] == [1, 2, 3, 4] and rss.max_mb == 10.0


def test_agents_that_vanished_are_skipped_and_the_turn_starts_over(fake_rss):
    _, reads = fake_rss
    rss = launch.AgentRss(per_call=4)
    rss.sample(list(range(1, 11)))
    rss.sample(list(range(1, 11)))  # turn now at 8
    rss.sample([1, 2, 3])  # seven agents gone: nothing at 8 or beyond, start over
    assert reads[-1] == 8 and rss.turn == 0
    rss.sample([1, 2, 3, 99])  # 99: no /proc entry (None), ignored
    assert reads[-4:] == [1, 2, 3, 99] and rss.max_mb == 8.0


def test_reads_a_real_process():
    rss = launch.AgentRss()
    rss.sample([os.getpid()])
    assert rss.max_mb is not None and rss.max_mb > 1.0
