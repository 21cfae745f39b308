"""The tree passes its linters: ruff for Python, clang-format (.clang-format) for C."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_python_passes_ruff():
    ruff = shutil.which("ruff")
    if not ruff:
        pytest.skip("ruff is not installed")
    r = subprocess.run([ruff, "check", ROOT], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:]


def test_c_is_clang_formatted():
    tool = shutil.which("clang-format")
    if not tool:
        pytest.skip("clang-format is not installed")
    files = sorted(glob.glob(os.path.join(ROOT, "nodes", "**", "*.[ch]"), recursive=True))
    files += [os.path.join(ROOT, "benchmarks", "peers", "embree_drt.c")]
    r = subprocess.run([tool, "--dry-run", "--Werror", *files], capture_output=True, text=True,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
