"""The checkers keep the code honest: ruff (the rule set in pyproject.toml) over the package, the benchmarks and
the tests, and mypy (its configuration in pyproject.toml) over the package and the benchmarks, 0 findings each."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_ruff_finds_nothing_in_the_package_the_benchmarks_or_the_tests():
    pytest.importorskip("ruff", reason="ruff is in the test extra")
    result = _run("ruff", "check", "--no-cache", "tacumi_transfer", "benchmarks", "tests")
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]


def test_ruff_would_flag_a_zip_without_strict(tmp_path):
    """The rule set is the one pyproject.toml states (bugbear included), not ruff's defaults."""
    pytest.importorskip("ruff", reason="ruff is in the test extra")
    bad = tmp_path / "bad.py"
    bad.write_text("pairs = list(zip([1], [2]))\n")
    result = _run("ruff", "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), str(bad), cwd=tmp_path)
    assert result.returncode == 1 and "B905" in result.stdout


def test_mypy_finds_nothing_in_the_package_or_the_benchmarks(tmp_path):
    pytest.importorskip("mypy", reason="mypy is in the test extra")
    result = _run("mypy", "--cache-dir", str(tmp_path / "mypy_cache"))  # files and options: pyproject.toml
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert "no issues found" in result.stdout
