"""The distributed bench's per-agent CPU figures come from the agents' own exit lines."""

from tools.bench_distributed import agent_cpu_figures


def test_agent_cpu_figures_read_every_agent_log(tmp_path):
    (tmp_path / "w0-robot0.log").write_text("noise\nagent robot0: 90 steps, 1000 us CPU per step (700 us in the step callback)\n")
    (tmp_path / "w0-robot1.log").write_text("agent robot1: 90 steps, 1200 us CPU per step (800 us in the step callback)\n"
                                            "agent robot1: zenoh threads 310 us per step (app 60, net 38, rx 102, tx 110)\n")
    (tmp_path / "w0-robot2.log").write_text("agent robot2: 90 steps, 1100 us CPU per step\n")  # --no-inline: no callback part
    (tmp_path / "router.log").write_text("nothing of the kind\n")
    out = agent_cpu_figures(str(tmp_path))
    assert out["agent_cpu_us_per_step"] == {"median": 1100.0, "max": 1200, "agents": 3}
    assert out["agent_step_cpu_us"] == {"median": 750.0, "max": 800, "agents": 2}
    assert out["agent_zenoh_threads_cpu_us"] == {"median": 310.0, "max": 310, "agents": 1}
    assert agent_cpu_figures(str(tmp_path / "missing")) == {}


def test_zenoh_thread_cpu_is_read_per_kind():
    """Threads named as Zenoh names its workers (rx-0, tx-0, app-0, net-0) are counted per kind;
    the rest of the process (the main thread is "python") is not."""
    import ctypes
    import threading

    from services.agent import zenoh_thread_cpu_ns

    libc = ctypes.CDLL("libc.so.6")
    ready, done = threading.Event(), threading.Event()

    def worker():
        libc.prctl(15, b"rx-7", 0, 0, 0)  # PR_SET_NAME: what /proc/<pid>/task/<tid>/comm shows
        sum(i * i for i in range(200_000))  # some CPU of its own
        ready.set()
        done.wait(10)

    t = threading.Thread(target=worker)
    t.start()
    try:
        assert ready.wait(10)
        kinds = zenoh_thread_cpu_ns()
    finally:
        done.set()
        t.join()
    assert set(kinds) == {"rx"} or set(kinds) - {"rx"} <= {"tx", "app", "net", "acc"}, kinds
    assert kinds["rx"] > 0


def test_per_step_worst_latency_quantiles():
    from array import array

    from services.world import _quantiles_ms

    out = _quantiles_ms(array("q", [k * 1_000_000 for k in range(10, 0, -1)]))  # 10 ms ... 1 ms
    assert out == {"p50": 5.5, "p90": 9.1, "max": 10.0, "steps": 10}
    assert _quantiles_ms(array("q")) is None


def _run(p99, cpu, matches=True, sps=100.0):
    return {"steps_per_s": sps, "latency_ms_p50": 14.0, "latency_ms_p99": p99, "startup_s": 3.5, "agent_rss_mb": 52.0,
            "zenoh_rtt_ms_p50": 0.45, "agent_cpu_us_per_step": {"median": cpu, "max": cpu + 50, "agents": 32},
            "matches_in_process": matches,
            "goals_met": {"steps_per_s>=50": sps >= 50, "latency_p99<20ms": p99 < 20, "startup<10s": True,
                          "agent_rss<80MB": True}}


def test_repeat_summary_counts_the_runs_that_met_each_goal():
    from tools.bench_distributed import repeat_summary

    out = repeat_summary([_run(18.0, 850), _run(21.0, 950, sps=40.0), _run(19.0, 870)])
    assert out["runs"] == 3
    assert out["latency_ms_p99"] == {"median": 19.0, "min": 18.0, "max": 21.0}
    assert out["agent_cpu_us_per_step"] == {"median": 870.0, "min": 850.0, "max": 950.0}
    assert out["goals_met_in_runs"] == {"steps_per_s>=50": 2, "latency_p99<20ms": 2, "startup<10s": 3,
                                        "agent_rss<80MB": 3}
    assert out["matches_in_process_all"] is True
    assert repeat_summary([_run(18.0, 850), _run(18.0, 850, matches=False)])["matches_in_process_all"] is False


def test_repeat_runs_the_bench_n_times_with_pauses(monkeypatch, capsys):
    import argparse
    import json

    import tools.bench_distributed as bd

    runs = iter([_run(18.0, 850), _run(21.0, 950)])
    monkeypatch.setattr(bd, "one_run", lambda args: next(runs))
    slept = []
    monkeypatch.setattr(bd.time, "sleep", slept.append)
    p = argparse.ArgumentParser()
    bd.add_arguments(p)
    assert bd.run(p.parse_args(["--repeat", "2", "--pause", "7", "--json"])) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["latency_ms_p99"] for r in out["runs"]] == [18.0, 21.0]
    assert out["summary"]["goals_met_in_runs"]["latency_p99<20ms"] == 1
    assert slept == [7.0]  # between the runs, not before the first or after the last


def test_repeat_needs_at_least_one_run():
    import argparse

    import pytest

    import tools.bench_distributed as bd
    from hnrn_core.errors import UserError

    p = argparse.ArgumentParser()
    bd.add_arguments(p)
    with pytest.raises(UserError, match="--repeat"):
        bd.run(p.parse_args(["--repeat", "0"]))


def test_a_failed_repeated_run_keeps_the_others_figures(monkeypatch, capsys):
    import argparse
    import json

    import tools.bench_distributed as bd
    from hnrn_core.errors import UserError

    calls = []

    def one_run(args):
        calls.append(1)
        if len(calls) == 2:
            raise UserError("the realtime run failed: see /tmp/x")
        return _run(18.0 + len(calls), 850)

    monkeypatch.setattr(bd, "one_run", one_run)
    monkeypatch.setattr(bd.time, "sleep", lambda s: None)
    p = argparse.ArgumentParser()
    bd.add_arguments(p)
    assert bd.run(p.parse_args(["--repeat", "3", "--json"])) == 1
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert [r["latency_ms_p99"] for r in out["runs"]] == [19.0, 21.0]
    assert out["failed_runs"] == [{"run": 2, "error": "the realtime run failed: see /tmp/x"}]
    assert out["summary"]["runs"] == 2
    assert "run 2/3 failed: the realtime run failed" in captured.err
