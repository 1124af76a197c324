"""Process helpers for fault tests: every process of a test carries a tag in its environment, so
orphans are found by scanning /proc (a killed launcher's children keep the tag, whatever their
process group), and killed by pid at the end."""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path


def new_tag() -> str:
    return f"hnrn-test-{uuid.uuid4().hex[:12]}"


def tagged_env(tag: str, **extra: str) -> dict:
    env = dict(os.environ, HNRN_TEST_TAG=tag, PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


def pids_with_tag(tag: str) -> list[int]:
    needle = f"HNRN_TEST_TAG={tag}".encode()
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if needle in (d / "environ").read_bytes().split(b"\0"):
                stat = (d / "stat").read_text()
                if stat.rsplit(")", 1)[1].split()[0] != "Z":  # a zombie is already dead
                    found.append(int(d.name))
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
    return found


def wait_no_tagged(tag: str, timeout: float = 10.0) -> list[int]:
    """Wait until no live process carries `tag`; returns the survivors (empty when none)."""
    deadline = time.monotonic() + timeout
    while True:
        left = pids_with_tag(tag)
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.1)


def kill_tagged(tag: str) -> None:
    for pid in pids_with_tag(tag):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
