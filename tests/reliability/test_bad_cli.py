"""Bad command lines and configs: one clear error line, a non-zero exit, never a traceback.

Each case runs the real `hnrn` console script in a subprocess. Service cases run against a live
router, so they fail for their own reason and not because nothing is listening."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tools.faults import Cluster

HNRN = [sys.executable, "-m", "tools.cli"]


def _check(argv: list[str], needle: str) -> None:
    p = subprocess.run([*HNRN, *argv], capture_output=True, text=True, timeout=90)
    assert p.returncode != 0, (argv, p.stdout[-500:])
    assert "Traceback" not in p.stderr, (argv, p.stderr[-2000:])
    errors = [line for line in p.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, (argv, p.stderr[-2000:])
    assert needle in errors[0], (argv, errors[0])


@pytest.mark.parametrize("argv,needle", [
    (["launch", "--scenario", "nosuch-4", "--no-progress"], "unknown scenario"),
    (["launch", "--scenario", "circle", "--agents", "-3"], "--agents"),
    (["launch", "--scenario", "circle-4", "--agents", "8"], "--agents"),
    (["launch", "--scenario", "circle-4", "--episodes", "-1"], "--episodes"),
    (["launch", "--no-local-learner"], "--no-local-learner goes with --learn"),
    (["launch", "--learn", "--listen", "udp/0.0.0.0:7447"], "--listen"),
    (["launch", "--port", "7447", "--listen", "tcp/0.0.0.0:7447"], "loopback --port"),
    (["bench", "learner-netns", "--duration", "5"], "--duration"),
    (["serve", "world", "--seed", "-4"], "--seed"),
    (["serve", "agent", "--robot", "robot0", "--policy-options", "{bad json"], "--policy-options"),
    (["serve", "world", "--zenoh-config", "/nonexistent/zenoh.json5"], "not found"),
    (["replay", "/nonexistent/run.mcap"], "not found"),
    (["evaluate", "--method", "nosuch", "--scenario", "circle-4"], "unknown method"),
    (["evaluate", "--method", "target", "--scenario", "circle-4", "--episodes", "-2"], "--episodes"),
])
def test_bad_arguments_give_one_error_line(argv, needle):
    _check(argv, needle)


@pytest.mark.slow
def test_bad_service_configs_against_a_live_router(tmp_path):
    with Cluster(tmp_path) as cluster:
        ep = ["--connect", cluster.endpoint]
        cases = [
            (["serve", "world", "--scenario", "nosuch-4", *ep], "unknown scenario"),
            (["serve", "world", "--scenario", "circle-0", *ep], "unknown scenario"),
            (["serve", "agent", "--robot", "robot0", "--policy", "nosuch", *ep], "unknown method"),
            (["serve", "agent", "--robot", "robot0", "--policy", "hnrn", "--policy-options",
              '{"weights_dir": "/nonexistent"}', *ep], "not found"),
            (["serve", "agent", "--robot", "bob", *ep], "bob"),
            (["serve", "learner", "--init-actor", str(tmp_path / "missing.npz"), *ep], "not found"),
            (["serve", "router", "--listen", cluster.endpoint], "in use"),  # the port the router holds
        ]
        for argv, needle in cases:
            _check(argv, needle)


@pytest.mark.parametrize("argv,needle", [
    (["serve", "world", "--scenario", "nosuch-4"], "unknown scenario"),
    (["serve", "world", "--scenario", "circle-0"], "unknown scenario"),
    (["serve", "world", "--max-steps", "0"], "--max-steps"),
    (["serve", "world", "--connect", "tcp/127.0.0.1:notaport"], "port"),
    (["serve", "agent", "--robot", "robot0", "--policy", "nosuch"], "unknown method"),
    (["serve", "agent", "--robot", "robot0", "--policy", "hnrn", "--policy-options", '{"weights_dir": "/nonexistent"}'],
     "not found"),
    (["serve", "agent", "--robot", "bob"], "bob"),
    (["serve", "agent", "--robot", "robot0", "--experience-batch", "0"], "--experience-batch"),
    (["serve", "agent", "--robot", "robot0", "--connect", "carrier-pigeon"], "not a zenoh endpoint"),
    (["serve", "learner", "--init-actor", "/nonexistent/actor.npz"], "not found"),
    (["serve", "recorder", "--output", "/tmp", "--flush-every", "1"], "is a directory"),
    (["serve", "recorder", "--output", "x.mcap", "--flush-every", "0"], "--flush-every"),
    (["serve", "router", "--listen", "tcp/127.0.0.1:99999"], "port"),
])
def test_service_config_is_checked_before_any_zenoh_session(argv, needle):
    """Nothing listens on the endpoint: a service that connected first would wait out the connect
    timeout and then blame the router; it must name its own config problem at once."""
    from services.transport import free_port

    dead = ["--connect", f"tcp/127.0.0.1:{free_port()}"] if "--connect" not in argv and argv[1] != "router" else []
    p = subprocess.run([*HNRN, *argv, *dead], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, (argv, p.returncode, p.stderr[-1000:])
    errors = [line for line in p.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and needle in errors[0], (argv, p.stderr[-2000:])
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    assert "cannot open a zenoh" not in p.stderr, errors[0]  # checked before connecting, not after
