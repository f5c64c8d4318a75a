"""The wheel installs one package, ``brdf``, with its data, and lives beside PyPI's
``tabulate``.

The project's wheel is built from a copy of the sources (so no build folder is left in
the tree), its file list is checked, and it is installed with PyPI's ``tabulate`` into a
fresh virtual environment. That environment reaches the dependencies (numpy, numba, ...)
through a folder of links to this environment's installed packages, leaving out this
project's own (its editable finder and metadata) and any ``tabulate``, so every module of
``brdf`` and every entry point the new interpreter finds comes from the wheel. Skipped
with a message when the package index cannot be reached.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PIP_TIMEOUT = 300
#: what the installed environment must not take from this one
OWN = ("brdf", "__editable__", "_brdf", "tabulate")


def _pip(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True,
                          timeout=PIP_TIMEOUT, cwd=cwd)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(ROOT / "brdf", src / "brdf",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
    dist = tmp_path_factory.mktemp("dist")
    out = _pip("wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q", "-w", str(dist), str(src))
    assert out.returncode == 0, out.stderr
    (path,) = dist.glob("*.whl")
    return path


def test_the_wheel_holds_one_top_level_package_and_its_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"brdf"}
    data = {str(p.relative_to(ROOT)) for p in (ROOT / "brdf").glob("*/data/**/*") if p.is_file()}
    assert data and data <= set(names)
    assert not [n for n in names if n.endswith((".pyc", ".nbi", ".nbc"))]
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "[brdf.models]" in text and "brdf.tabulate.specs:register" in text


def _dependency_links(folder: Path) -> None:
    """Links to every installed distribution of this environment but the project's own."""
    folder.mkdir()
    sites = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    for site in sites:
        for entry in Path(site).iterdir():
            if entry.name.lower().startswith(OWN) or entry.suffix == ".pth" or (folder / entry.name).exists():
                continue
            (folder / entry.name).symlink_to(entry)


_CHECK = r"""
import importlib.util, json, sys
import tabulate
table = tabulate.tabulate([[1]])
from brdf import models
lambert = models.from_spec({"model": "lambert"})
baked = models.from_spec({"model": "table", "source": {"model": "lambert"}, "shape": [4, 4, 8]})
print(json.dumps({
    "tabulate": tabulate.__file__, "brdf": models.__file__, "table": table,
    "lambert": lambert.eval([[0, 0, 1]], [[0, 0, 1]]).tolist(), "baked": type(baked).__module__,
    "top_level": {name: importlib.util.find_spec(name) is not None for name in ("models", "service")},
}))
"""


def test_installed_beside_pypi_tabulate(wheel, tmp_path):
    download = tmp_path / "download"
    got = _pip("download", "--no-deps", "--only-binary", ":all:", "-q", "-d", str(download), "tabulate")
    if got.returncode != 0:
        pytest.skip("PyPI's tabulate cannot be downloaded (package index not reachable?): "
                    + (got.stderr.strip().splitlines() or ["no message"])[-1])
    (tabulate_wheel,) = download.glob("*.whl")
    env = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, timeout=120)
    python = env / "bin" / "python"
    out = _pip("--python", str(python), "install", "--no-deps", "--no-index", "-q", str(wheel),
               str(tabulate_wheel))
    assert out.returncode == 0, out.stderr
    site = Path(subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    _dependency_links(tmp_path / "deps")
    (site / "dependencies.pth").write_text(str(tmp_path / "deps") + "\n")

    run_env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    run_env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
    out = subprocess.run([python, "-c", _CHECK], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                         env=run_env)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout.splitlines()[-1])
    assert Path(found["tabulate"]).is_relative_to(site)  # PyPI's, not ours
    assert Path(found["brdf"]).is_relative_to(site)      # the wheel's, not the editable tree
    assert found["table"].split() == ["-", "1", "-"]
    assert found["lambert"] == [[pytest.approx(0.8 / math.pi, rel=1e-12)] * 3]  # default albedo / pi
    assert found["baked"].startswith("brdf.tabulate.")  # "table" registered through the entry point
    assert found["top_level"] == {"models": False, "service": False}
