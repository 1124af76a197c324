"""Without the ros2 extra, the ROS 2 commands say in one line what to install (no traceback)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HIDE_RCLPY = "import sys; sys.modules['rclpy'] = None; from tools.cli import main; sys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize("argv", [
    ["drive", "--ros2", "--robot", "tb3", "--goal", "1", "0"],
    ["serve", "ros2-bridge", "--connect", "tcp/127.0.0.1:9"],
    ["launch", "--scenario", "circle-4", "--ros2", "--no-progress"],
])
def test_a_missing_rclpy_is_one_line_naming_the_extra(argv):
    out = subprocess.run([sys.executable, "-c", HIDE_RCLPY, *argv], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr[-2000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install -e '.[ros2]'" in lines[0] and "Traceback" not in out.stderr


def test_drive_needs_the_ros2_flag_and_a_namespace():
    out = subprocess.run([sys.executable, "-m", "tools.cli", "drive", "--robot", "tb3", "--goal", "1", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "pass --ros2" in out.stderr
    out = subprocess.run([sys.executable, "-m", "tools.cli", "drive", "--ros2", "--robot", "my robot", "--goal", "1", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "not a ROS namespace" in out.stderr
