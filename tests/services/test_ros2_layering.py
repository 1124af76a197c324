"""rclpy stays in the bridge processes: hnrn_core and the agent never import it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROS = {"rclpy", "rosbags", "sensor_msgs", "nav_msgs", "geometry_msgs", "rosgraph_msgs", "std_msgs", "builtin_interfaces",
       "tf2_msgs"}


def _roots(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_no_core_or_agent_source_imports_ros():
    files = sorted((ROOT / "hnrn_core").rglob("*.py")) + [ROOT / "services" / "agent.py", ROOT / "services" / "messages.py",
                                                          ROOT / "services" / "transport.py"]
    assert {str(f.relative_to(ROOT)): sorted(_roots(f) & ROS) for f in files if _roots(f) & ROS} == {}


def test_the_agent_process_loads_no_ros():
    code = ("import sys, services.agent, services.main, services.ros2_convert\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {sorted(ROS)!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"
