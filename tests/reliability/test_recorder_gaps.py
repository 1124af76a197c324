"""A recorder loses nothing that zenoh-ext's AdvancedSubscriber gives up on.

zenoh-ext (1.10) holds every live sample back while the recorder's start-up history query is
open, and when that query ends it delivers what it holds, *declaring* any gap in a stream's
sequence numbers missed: no recovery query for it. Under load that is what happened to a
restarted recorder in the 10-minute soak: its history query stays open while busy processes'
caches answer, the router drops some live realtime (DROP) samples towards it meanwhile, and
those were lost although the publishers' caches still held them (84 messages within 0.2 s of
the restarts).

The test makes both conditions certain, with real processes: the router downsamples one
recorded stream on its way out (robot0's pose, which only the recorder subscribes to: every
other sample dropped, as congestion would), and a queryable that answers the history query only
after 2 s keeps it open. Every pose the world published while the recorder was up must be in
the recording (the recorder fetches what zenoh-ext reports missed from the publisher's cache).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tools.faults import REPO, Cluster, Observer

pytestmark = pytest.mark.slow

SLOW_QUERYABLE = r"""
import sys, threading, time, zenoh
from services.transport import ZenohConfig, open_session
held = []
def on_query(query):  # never block a callback: keep the query, let a timer finish it
    held.append(query)
    threading.Timer(float(sys.argv[2]), lambda: held.remove(query) or query.drop()).start()
with open_session(ZenohConfig(connect=[sys.argv[1]])) as s:
    # a cache-like queryable under a recorded key's @adv: the recorder's history query reaches it
    q = s.declare_queryable("hnrn/w0/slowpoke/@adv/pub/0/0/_", on_query)
    token = s.liveliness().declare_token("hnrn/w0/slowpoke/alive")
    time.sleep(float(sys.argv[3]))
"""

ROUTER_DROPS_POSES = {
    "downsampling": [{"flows": ["egress"], "messages": ["put"],
                      "rules": [{"key_expr": "hnrn/w0/robot0/pose", "freq": 5.0}]}],
}


def _poses_and_ticks(path) -> tuple[set[int], set[int]]:
    """robot0's pose stamps and the clock's, each recorded exactly once (the catch-up fetches the
    first seconds again: the recorder must skip what it already wrote)."""
    from collections import Counter

    from mcap.reader import make_reader

    poses, ticks = Counter(), Counter()
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["hnrn/w0/robot0/pose", "hnrn/w0/clock"]):
            (poses if channel.topic.endswith("pose") else ticks)[message.publish_time] += 1
    for name, seen in (("pose", poses), ("clock", ticks)):
        twice = sorted(k for k, n in seen.items() if n > 1)
        assert not twice, f"{name} recorded more than once: {twice[:5]}"
    return set(poses), set(ticks)


def test_recorder_recovers_what_its_history_flush_declared_missed(tmp_path):
    conf = tmp_path / "router.json5"
    conf.write_text(json.dumps(ROUTER_DROPS_POSES))
    rec = tmp_path / "rec.mcap"
    with Cluster(tmp_path / "logs", router_config=str(conf)) as cluster, \
            Observer(cluster.endpoint, cmds=False, states=False) as obs:
        slow = subprocess.Popen([sys.executable, "-c", SLOW_QUERYABLE, cluster.endpoint, "2.0", "40"], cwd=str(REPO),
                                env=cluster.env, stdin=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 30
            while "hnrn/w0/slowpoke/alive" not in obs.live_tokens() and time.monotonic() < deadline:
                time.sleep(0.1)
            for i in range(2):
                cluster.start(f"robot{i}", "agent", ["--robot", f"robot{i}", "--policy", "target"])
            cluster.start("recorder", "recorder", ["--output", str(rec), "--world", "w0"])
            # 40 ticks at 10 Hz: the recorder's first 2 s go by with its history query open
            cluster.start("world", "world", ["--scenario", "circle-2", "--seed", "0", "--mode", "realtime",
                                             "--max-steps", "40", "--no-early-stop", "--wait-for", "recorder"])
            assert cluster.wait("world", 90) == 0, cluster.log("world")
            assert cluster.stop("recorder", timeout_s=30) == 0, cluster.log("recorder")
        finally:
            slow.terminate()
            slow.wait(10)
        with obs.lock:
            published = {c.stamp_ns for _, c in obs.seen.clock if c.episode == 0}
    poses, ticks = _poses_and_ticks(rec)
    assert len(published) == 41 and ticks == published  # clock is BLOCK: nothing dropped on the way
    # every tick published robot0's pose (half of them dropped on the live path by the router)
    missing = sorted((published - poses))
    assert not missing, (f"{len(missing)} of {len(published)} poses lost; recorder said: {cluster.log('recorder', 3)}")


def test_recorder_fetches_from_the_caches_what_never_reached_it(tmp_path):
    """A stream whose samples after the recorder's start never arrive live (as for the streams
    a restarted recorder in the soak got nothing of for its first 0.4 s): a publisher that keeps
    its samples to its own session (allowed_destination SESSION_LOCAL) but caches them as every
    recorded stream does. zenoh-ext's history covers only what was cached when the recorder
    asked; the recorder's catch-up queries (1.5 s and 3.5 s after start) must fetch what was
    published in its first seconds."""
    import zenoh
    import zenoh.ext as zx

    from services import messages as msg
    from services.transport import ZenohConfig, open_session

    rec = tmp_path / "rec.mcap"
    key = "hnrn/w0/robot0/pose"
    with Cluster(tmp_path / "logs") as cluster, open_session(ZenohConfig(connect=[cluster.endpoint])) as s, \
            Observer(cluster.endpoint, cmds=False, states=False) as obs:
        pub = zx.declare_advanced_publisher(
            s, key, allowed_destination=zenoh.Locality.SESSION_LOCAL, cache=zx.CacheConfig(max_samples=50),
            sample_miss_detection=zx.MissDetectionConfig(heartbeat=None), publisher_detection=True)
        stamps: list[tuple[float, int]] = []

        def put(k: int) -> None:
            stamp = msg.stamp_ns(k, 0.1)
            pub.put(msg.encode_pose(stamp, 0.1 * k, 0.0), attachment=msg.encode_attachment(stamp, k, 0))
            stamps.append((time.monotonic(), stamp))

        k = 0
        for _ in range(10):  # 1 s before the recorder: what its history query gets
            put(k)
            k += 1
            time.sleep(0.1)
        cluster.start("recorder", "recorder", ["--output", str(rec), "--world", "w0"])
        deadline = time.monotonic() + 30
        while "hnrn/w0/recorder/alive" not in obs.live_tokens() and time.monotonic() < deadline:
            put(k)
            k += 1
            time.sleep(0.1)
        t_live = time.monotonic()
        while time.monotonic() < t_live + 4.5:  # past both catch-ups (cache: 5 s at 10 Hz)
            put(k)
            k += 1
            time.sleep(0.1)
        assert cluster.stop("recorder", timeout_s=30) == 0, cluster.log("recorder")
        pub.undeclare()
    poses, _ = _poses_and_ticks(rec)
    # everything published from the recorder's token to 1 s later (inside the first 1.5 s after
    # its start that the catch-ups ask for)
    wanted = {stamp for t, stamp in stamps if t_live <= t <= t_live + 1.0}
    assert len(wanted) >= 8
    missing = sorted(wanted - poses)
    assert not missing, (f"{len(missing)} of {len(wanted)} cached samples never recorded; "
                         f"recorder said: {cluster.log('recorder', 3)}")
