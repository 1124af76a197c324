"""Layering: the core never imports transport, recording, services, tools or deploy."""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import hnrn_core

FORBIDDEN = ("zenoh", "mcap", "mcap_protobuf", "foxglove_schemas_protobuf", "services", "tools", "deploy")
CORE = Path(hnrn_core.__file__).parent


def core_modules() -> list[str]:
    return sorted(m.name for m in pkgutil.walk_packages([str(CORE)], prefix="hnrn_core."))


@pytest.mark.slow  # imports torch, numba, pybullet: ~5 s
def test_importing_every_core_module_leaves_forbidden_packages_out():
    modules = core_modules()
    assert "hnrn_core.world" in modules and "hnrn_core.env" in modules and len(modules) > 10
    code = (
        "import importlib, json, sys\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})\n"
        "print(json.dumps(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__"):
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                roots.add(node.args[0].value.split(".")[0])
    return roots


def test_no_core_source_file_imports_forbidden_packages():
    """Also catches imports hidden inside functions, which the subprocess check cannot see."""
    offenders = {}
    for path in sorted(CORE.rglob("*.py")):
        bad = _imported_roots(path) & set(FORBIDDEN)
        if bad:
            offenders[str(path.relative_to(CORE))] = sorted(bad)
    assert offenders == {}


def test_source_scan_would_catch_a_forbidden_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    import zenoh\n    from services.world import main\n    importlib.import_module('mcap.writer')\n")
    assert _imported_roots(f) >= {"zenoh", "services", "mcap"}


def test_agent_side_core_modules_do_not_load_numba_or_torch():
    """Agent processes import the policy interface, the target controller and scenarios only."""
    code = (
        "import json, sys\n"
        "import hnrn_core.config, hnrn_core.geometry, hnrn_core.policies.base, hnrn_core.policies.target\n"
        "import hnrn_core.scenarios, hnrn_core.metrics, hnrn_core.errors\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'torch', 'pybullet'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
