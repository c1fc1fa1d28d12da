"""`flowdrive --help` and every `flowdrive <cmd> --help` import no heavy package (cli.py's
start-up rule: a command module imports its stage inside the command function)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flowdrive_pipeline.cli import COMMANDS

REPO = Path(__file__).resolve().parent.parent
HEAVY = ("torch", "scipy", "matplotlib", "zarr", "cv2", "sklearn", "ray", "pyarrow", "numpy",
         "shapely", "tqdm")

# Runs the CLI as the `flowdrive` script does, then prints the heavy packages it imported.
PROBE = """
import json, sys
{preamble}
sys.argv = ["flowdrive", *sys.argv[1:]]
from flowdrive_pipeline.cli import main
try:
    main()
except SystemExit:
    pass
print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}} & set({heavy!r}))))
"""


def heavy_imports(*args: str, preamble: str = "", expect: str = "Usage") -> list[str]:
    """The packages of HEAVY that `flowdrive <args>` imports, run in a fresh interpreter
    (`expect`: a word its output must contain)."""
    code = PROBE.format(preamble=preamble, heavy=HEAVY)
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "100"}
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env=env, cwd=REPO, check=True)  # fmt: skip
    assert expect in done.stdout, done.stdout + done.stderr  # the command did its work
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_top_level_help_imports_no_heavy_package() -> None:
    assert heavy_imports("--help") == []


@pytest.mark.parametrize("name", [name for name, _, _ in COMMANDS])
def test_command_help_imports_no_heavy_package(name: str) -> None:
    assert heavy_imports(name, "--help") == []


def test_status_of_a_plan_imports_neither_torch_nor_scipy(tmp_path: Path) -> None:
    """`flowdrive status PLAN` reads configs (train/config.py -> model.config), never a model:
    the model package imports torch only where a model is built."""
    plan = str(REPO / "manifests" / "experiments" / "demo.toml")
    imported = heavy_imports("status", plan, "-w", str(tmp_path), expect="missing")
    assert not {"torch", "scipy"} & set(imported), imported


def test_the_probe_reports_a_heavy_import() -> None:
    # what a command module with `from scipy import signal` at its top would do
    assert heavy_imports("--help", preamble="import scipy.signal") == ["numpy", "scipy"]
