"""Shared helpers: the repository root and the project's CLIs (built by cargo
in the folder run.sh names in ICRL_BIN_DIR)."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "env" / "tests" / "fixtures" / "drawings"


def cli(name: str, *args: str) -> str:
    """Runs a project CLI and returns its stdout; fails the test on an error exit."""
    bin_dir = os.environ.get("ICRL_BIN_DIR")
    if not bin_dir:
        pytest.fail("ICRL_BIN_DIR is not set: run the Python tests through python/tests/run.sh")
    out = subprocess.run([str(pathlib.Path(bin_dir) / name), *args], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, f"{name} {' '.join(args)}: {out.stderr}"
    return out.stdout


def cli_json(name: str, *args: str):
    return json.loads(cli(name, *args))
