"""teleop_core is ROS-free: every module imports with rclpy and the message packages made
unavailable, and the lint rule (src/teleop_core/ruff.toml, TID251) bans their import there.

Both checks are shown to fail on a deliberate rclpy import."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import teleop_core

ROS_PACKAGES = ("rclpy", "builtin_interfaces", "sensor_msgs", "std_msgs", "geometry_msgs",
                "diagnostic_msgs", "rosgraph_msgs", "rcl_interfaces")
ROOT = Path(__file__).resolve().parents[2]


def _import_every_module_without_ros(package: str, path: Path) -> subprocess.CompletedProcess[str]:
    """Import every module of `package` (found under `path`) in a fresh interpreter in which
    importing any ROS package fails."""
    script = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        for name in {ROS_PACKAGES!r}:
            sys.modules[name] = None  # import raises ImportError
        sys.path.insert(0, {str(path.parent)!r})
        package = importlib.import_module({package!r})
        for info in pkgutil.walk_packages(package.__path__, {package!r} + "."):
            importlib.import_module(info.name)
        print("imported", len(list(pkgutil.walk_packages(package.__path__))))
    """)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, check=False)


def test_every_core_module_imports_without_rclpy() -> None:
    core = Path(teleop_core.__file__).parent
    done = _import_every_module_without_ros("teleop_core", core)
    assert done.returncode == 0, done.stderr
    assert "imported" in done.stdout


def test_the_import_check_fails_on_an_rclpy_import(tmp_path: Path) -> None:
    package = tmp_path / "corelike"
    package.mkdir()
    (package / "__init__.py").write_text("", encoding="utf-8")
    (package / "uses_ros.py").write_text("from rclpy.node import Node\n", encoding="utf-8")
    done = _import_every_module_without_ros("corelike", package)
    assert done.returncode != 0
    assert "rclpy" in done.stderr


def _lint_as_core_module(source: str) -> subprocess.CompletedProcess[str]:
    path = ROOT / "src/teleop_core/teleop_core/probe.py"  # not written: ruff reads stdin
    return subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--select", "TID251", "--stdin-filename",
         str(path), "-"], input=source, capture_output=True, text=True, timeout=60,
        check=False, cwd=ROOT)


def test_the_lint_rule_bans_rclpy_in_core_only() -> None:
    banned = _lint_as_core_module("from rclpy.node import Node\n\nprint(Node)\n")
    assert banned.returncode != 0
    assert "TID251" in banned.stdout
    assert "ROS-free" in banned.stdout
    assert _lint_as_core_module("import math\n\nprint(math.pi)\n").returncode == 0
    runtime = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--select", "TID251", "--stdin-filename",
         str(ROOT / "src/teleop_runtime/teleop_runtime/probe.py"), "-"],
        input="from rclpy.node import Node\n\nprint(Node)\n", capture_output=True, text=True,
        timeout=60, check=False, cwd=ROOT)
    assert runtime.returncode == 0, runtime.stdout
