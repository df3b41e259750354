"""The packages are real ament_python packages: colcon builds them into the `ros2 run` layout."""

from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = sorted(p.name for p in (ROOT / "src").iterdir() if (p / "package.xml").exists())
NODES = {
    "teleop_sim": "teleop_sim_node",
    "teleop_master": "teleop_master_node",
    "teleop_slave": "teleop_slave_node",
    "teleop_channel": "teleop_channel_node",
    "teleop_estimator": "teleop_estimator_node",
    "teleop_hardware": "teleop_hardware_node",
    "teleop_bringup": "teleop",
}


@pytest.mark.parametrize("package", PACKAGES)
def test_package_manifest_is_format_3_ament_python(package: str) -> None:
    root = ET.parse(ROOT / "src" / package / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.findtext("export/build_type") == "ament_python"
    assert (ROOT / "src" / package / "resource" / package).is_file()
    assert "script_dir=$base/lib/" + package in (ROOT / "src" / package / "setup.cfg").read_text()


def test_colcon_build_gives_the_ros2_run_layout(tmp_path: Path) -> None:
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    assert colcon is not None, "colcon is installed with the dev requirements"
    build = subprocess.run(
        [colcon, "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(ROOT / "src"),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False,
    )
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    assert f"{len(PACKAGES)} packages finished" in build.stdout
    for package, exe in NODES.items():
        script = tmp_path / "install" / package / "lib" / package / exe
        assert script.is_file(), f"missing {script}"
        marker = (tmp_path / "install" / package / "share" / "ament_index" / "resource_index"
                  / "packages" / package)
        assert marker.is_file()
