"""The distributed bench's per-agent CPU figures come from the agents' own exit lines."""

from tools.bench_distributed import agent_cpu_figures


def test_agent_cpu_figures_read_every_agent_log(tmp_path):
    (tmp_path / "w0-robot0.log").write_text("noise\nagent robot0: 90 steps, 1000 us CPU per step (700 us in the step callback)\n")
    (tmp_path / "w0-robot1.log").write_text("agent robot1: 90 steps, 1200 us CPU per step (800 us in the step callback)\n")
    (tmp_path / "w0-robot2.log").write_text("agent robot2: 90 steps, 1100 us CPU per step\n")  # --no-inline: no callback part
    (tmp_path / "router.log").write_text("nothing of the kind\n")
    out = agent_cpu_figures(str(tmp_path))
    assert out["agent_cpu_us_per_step"] == {"median": 1100.0, "max": 1200, "agents": 3}
    assert out["agent_step_cpu_us"] == {"median": 750.0, "max": 800, "agents": 2}
    assert agent_cpu_figures(str(tmp_path / "missing")) == {}
