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
