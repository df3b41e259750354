"""matplotlib is imported only when a figure is drawn, never by runs that draw none."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_PROBE = """
import contextlib, io, json, sys
from teleop_bringup.cli import main
stdout = io.StringIO()
with contextlib.redirect_stdout(stdout):
    status = main(sys.argv[1:])
print(json.dumps({"status": status, "matplotlib": "matplotlib" in sys.modules,
                  "metrics": json.loads(stdout.getvalue()) if status == 0 else None}))
"""


def _probe(*argv: str) -> dict[str, object]:
    """Run `teleop ARGV...` in a fresh interpreter; its status, metrics and imported matplotlib."""
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, *argv],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def test_cli_import_does_not_import_matplotlib() -> None:
    done = subprocess.run(
        [sys.executable, "-c",
         "import sys, teleop_bringup.cli; print('matplotlib' in sys.modules)"],
        capture_output=True, text=True, timeout=120, check=True,
    )
    assert done.stdout.strip() == "False"


def test_experiment_without_figures_does_not_import_matplotlib(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = _probe("experiment", "thesis-6.2.1", "--set", "duration=0.2", "--out", str(out),
                    "--no-figures", "--no-bag", "--json")
    assert result["status"] == 0
    assert isinstance(result["metrics"], dict)
    assert result["metrics"]["scenario"] == "thesis-6.2.1"
    assert (out / "metrics.json").is_file()
    assert not (out / "responses.png").exists()
    assert result["matplotlib"] is False


def test_experiment_with_figures_draws_them_in_the_figure_worker(tmp_path: Path) -> None:
    """The control: the same run with its figure writes the PNG, drawn by the worker process
    (`FigureWorker`), so the run's own process still never imports matplotlib."""
    out = tmp_path / "run"
    result = _probe("experiment", "thesis-6.2.1", "--set", "duration=0.2", "--out", str(out),
                    "--no-bag", "--json")
    assert result["status"] == 0
    assert (out / "responses.png").stat().st_size > 0
    assert result["matplotlib"] is False


def test_figure_drawn_in_process_imports_matplotlib(tmp_path: Path) -> None:
    """`write_outputs(figures=True)` draws in the calling process: matplotlib is loaded then."""
    script = (
        "import sys\n"
        "from pathlib import Path\n"
        "from teleop_bringup.experiment import export\n"
        "from teleop_bringup.experiment.metrics import compute_metrics\n"
        "from teleop_bringup.experiment.runner import run\n"
        "from teleop_bringup.experiment.scenarios import scenario\n"
        "s = scenario('thesis-6.2.1')\n"
        "rec = run(s.build(s.resolve(['duration=0.2'])))\n"
        "assert 'matplotlib' not in sys.modules\n"
        f"export.write_outputs(rec, compute_metrics(rec), Path({str(tmp_path)!r}),\n"
        "                      bag_rate_hz=None, figures=True)\n"
        "print('matplotlib' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
    assert (tmp_path / "responses.png").stat().st_size > 0
