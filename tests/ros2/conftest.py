"""ROS 2 tests need the ros2 extra (`pip install -e '.[ros2]'`, which `make test` installs)."""

import pytest

pytest.importorskip("rclpy", reason="the ros2 extra is not installed: pip install -e '.[ros2]'")
pytest.importorskip("rosbags", reason="the ros2 extra is not installed: pip install -e '.[ros2]'")
