"""numba's cache folder is named for every kernel source of the package, so a change to a
helper of one module gives every kernel a fresh compilation (brdf/kernel_cache.py)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from brdf import kernel_cache

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def tree(tmp_path) -> Path:
    """A copy of the package's sources."""
    copy = tmp_path / "brdf"
    shutil.copytree(kernel_cache.PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def test_a_changed_helper_of_another_module_moves_the_cache(tree):
    """sampling/kernels.py inlines helpers of tables/lookup.py: changing one of them (not
    the kernels' own file) changes the folder every kernel is cached in."""
    env = {"NUMBA_CACHE_DIR": "/cache"}
    before = kernel_cache.cache_dir(tree, env)
    assert before == kernel_cache.cache_dir(kernel_cache.PACKAGE, env)  # where the tree lies does not matter
    assert "tabulate/tables/lookup.py" in kernel_cache.kernel_sources(tree)
    assert "_halfdiff" in (tree / "tabulate" / "sampling" / "kernels.py").read_text()
    lookup = tree / "tabulate" / "tables" / "lookup.py"
    text = lookup.read_text()
    lookup.write_text(text.replace("def _halfdiff(", "def _halfdiff(  ", 1))
    assert kernel_cache.cache_dir(tree, env) != before
    lookup.write_text(text)
    assert kernel_cache.cache_dir(tree, env) == before
    for kernels in ("models/kernels/directions.py", "tabulate/neural/network.py"):
        path = tree / kernels
        path.write_text(path.read_text() + "\n")
        assert kernel_cache.cache_dir(tree, env) != before, kernels
        path.write_text(path.read_text()[:-1])


def test_modules_without_kernels_do_not_move_it(tree):
    env = {"NUMBA_CACHE_DIR": "/cache"}
    before = kernel_cache.cache_dir(tree, env)
    for module in ("service/app.py", "models/registry.py"):
        path = tree / module
        path.write_text(path.read_text() + "\n# changed\n")
    assert kernel_cache.cache_dir(tree, env) == before


def test_the_user_s_folder_is_the_parent(tree):
    key = kernel_cache.sources_key(tree)
    assert kernel_cache.cache_dir(tree, {"NUMBA_CACHE_DIR": "/u/c"}) == Path("/u/c", "brdf-kernels-" + key)
    # a process started from one that imported brdf inherits the folder itself: not nested
    inherited = {"NUMBA_CACHE_DIR": f"/u/c/brdf-kernels-{'0' * 20}"}
    assert kernel_cache.cache_dir(tree, inherited) == Path("/u/c", "brdf-kernels-" + key)
    assert kernel_cache.cache_dir(tree, {}).name == "brdf-kernels-" + key


_CHECK = r"""
import json, os, sys
if sys.argv[1] == "numba-first":
    import numba
import brdf
import numba
import numpy as np
from brdf.tabulate.neural import network
network.mlp(np.ones((1, 2)), network.pack([np.eye(2), np.zeros(2)]))
print(json.dumps({"env": os.environ["NUMBA_CACHE_DIR"], "config": numba.config.CACHE_DIR}))
"""


@pytest.mark.parametrize("order", ["brdf-first", "numba-first"])
def test_kernels_compile_into_the_folder(tmp_path, order):
    """In a fresh interpreter (numba imported before brdf or not), a compiled kernel is
    written into the folder for this tree's sources, under the user's NUMBA_CACHE_DIR."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", _CHECK, order], capture_output=True, text=True, env=env,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    expect = tmp_path / ("brdf-kernels-" + kernel_cache.sources_key())
    assert got == {"env": str(expect), "config": str(expect)}
    assert list(expect.rglob("*.nbi")), "the kernel was cached in the folder"
    assert [p.name for p in tmp_path.iterdir()] == [expect.name]
