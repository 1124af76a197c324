"""ROS 2 tests need the ros2 extra (`pip install -e '.[ros2]'`, which `make test` installs).
Without it they are not collected, and pytest's header says so."""

import importlib.util

MISSING = [m for m in ("rclpy", "rosbags") if importlib.util.find_spec(m) is None]

if MISSING:
    collect_ignore_glob = ["test_*.py"]

    def pytest_report_header(config):
        return f"tests/ros2 not run: {', '.join(MISSING)} missing (install the ros2 extra: pip install -e '.[ros2]')"
