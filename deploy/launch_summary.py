"""The lines `hnrn launch` prints about a finished run (deploy/launch.py's `LaunchResult`)."""

from __future__ import annotations


def summary_lines(res) -> list[str]:
    from deploy.launch import EXIT_COMPLETED_WITH_FAILURES, EXIT_FAILED

    lines = []
    for w in res.worlds:
        for ep in w["episodes"]:
            m = ep["metrics"]
            sps = ep["steps"] / ep["wall_s"] if ep["wall_s"] > 0 else float("nan")
            lines.append(f"{w['world']} episode {ep['episode']} seed {ep['seed']}: success={m['success']} "
                         f"robot_success={m['robot_success_rate']:.3f} collision_rate={m['collision_rate']:.3f} "
                         f"steps={ep['steps']} time_spent_s={m['time_spent_s']:.1f} lost={ep['lost']} "
                         f"({sps:.1f} steps/s)")
        lat = w.get("latency_ms_p50")
        if lat is not None:
            lines.append(f"{w['world']} scan->cmd latency p50 {lat:.2f} ms p99 {w['latency_ms_p99']:.2f} ms, "
                         f"deadline misses {w['deadline_misses']}")
    if res.startup_s is not None:
        lines.append(f"all agents live after {res.startup_s:.2f} s; max agent RSS "
                     f"{res.agent_rss_mb:.1f} MB" if res.agent_rss_mb else f"all agents live after {res.startup_s:.2f} s")
    if res.experience_per_s:
        lines.append(f"experience {res.experience_per_s:.0f} transitions/s")
    if res.record:
        lines.append(f"recording: {', '.join(res.recordings or [res.record])}")
    lines.append(f"logs: {res.log_dir}")
    if res.deaths:
        lines.append(f"processes that died: {len(res.deaths)}")
        lines += [f"  {d['line']}" for d in res.deaths]
    if res.returncode == EXIT_COMPLETED_WITH_FAILURES:
        lines.append(f"hnrn launch: completed with failures (exit code {EXIT_COMPLETED_WITH_FAILURES}): "
                     f"{len(res.deaths)} process death(s) above; their logs are in {res.log_dir}")
    elif res.returncode == EXIT_FAILED:
        lines.append(f"hnrn launch: failed (exit code {EXIT_FAILED}): see the messages above and {res.log_dir}")
    return lines
