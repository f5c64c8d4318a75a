"""``brdf bake`` / ``brdf info`` through the console entry point: a batch with broken
sources, an interrupted and resumed batch, shards, formats and usage errors."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

from brdf import tabulate
from brdf.service.cli import main
from brdf.tabulate import cli

SHAPE = "12,10,16"


@pytest.fixture(autouse=True)
def quick_error_estimate(monkeypatch):
    # the stored bake error is not under test here: estimate it on few pairs
    monkeypatch.setattr(sys.modules["brdf.tabulate.tables.bake"], "DEFAULT_ERROR_PAIRS", 1 << 12)


@pytest.fixture
def materials(tmp_path):
    path = tmp_path / "materials.json"
    path.write_text(json.dumps([
        {"id": "grey", "spec": {"model": "lambert", "albedo": 0.4}},
        {"id": "broken", "spec": {"model": "lambert", "albedo": 7}},
        {"id": "felt", "spec": {"model": "nbrdf", "material": "pink-felt"}},
    ]))
    return str(path)


def _outputs(out):
    return sorted(os.listdir(out)) if os.path.isdir(out) else []


def test_batch_keeps_going_past_bad_sources(tmp_path, materials, capsys):
    out = str(tmp_path / "out")
    bad_binary = tmp_path / "damaged.binary"
    bad_binary.write_bytes(b"\x5a\x00\x00\x00" * 3 + b"\0" * 10)
    single = tmp_path / "one.json"
    single.write_text(json.dumps({"id": "bright", "spec": {"model": "lambert", "albedo": 0.9}}))
    rc = main(["bake", materials, str(single), "chrome", str(bad_binary), "no-such-material",
               str(tmp_path / "nope.json"), "--out", out, "--shape", SHAPE])
    err = capsys.readouterr().err
    assert rc == 1
    assert _outputs(out) == ["bright.exr", "chrome.exr", "felt.exr", "grey.exr"]
    failures = [line for line in err.splitlines() if line.startswith("brdf: failed:")]
    assert len(failures) == 4
    assert any("broken" in f and "lambert.albedo" in f for f in failures)
    assert any("damaged" in f and "damaged.binary" in f for f in failures)
    assert any("no-such-material" in f for f in failures)
    assert any("nope.json" in f for f in failures)
    grey = tabulate.load(os.path.join(out, "grey.exr"))
    assert grey.shape == (12, 10, 16) and grey.source == {"model": "lambert", "albedo": 0.4}
    assert np.allclose(grey.values[grey.values > 0], np.float32(0.4 / np.pi))


def test_interrupted_batch_resumes(tmp_path, materials, capsys, monkeypatch):
    out = str(tmp_path / "out")
    bake_module = sys.modules["brdf.tabulate.tables.bake"]
    real = bake_module.bake
    calls = []

    def flaky(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(bake_module, "bake", flaky)
    with pytest.raises(KeyboardInterrupt):
        main(["bake", materials, "chrome", "--out", out, "--shape", SHAPE])
    assert _outputs(out) == ["grey.exr"]  # complete outputs only, no temporary files

    # interrupted while writing: nothing half-written is left
    from brdf.tabulate.tables import exr

    def dies_writing(table, path):
        with open(path, "wb") as f:
            f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(bake_module, "bake", real)
    monkeypatch.setattr(exr, "write", dies_writing)
    with pytest.raises(KeyboardInterrupt):
        main(["bake", materials, "chrome", "--out", out, "--shape", SHAPE])
    assert _outputs(out) == ["grey.exr"]
    monkeypatch.undo()

    # a damaged output counts as not complete
    with open(os.path.join(out, "chrome.exr"), "wb") as f:
        f.write(b"not an exr")
    before = os.stat(os.path.join(out, "grey.exr")).st_mtime_ns
    capsys.readouterr()
    rc = main(["bake", materials, "chrome", "--out", out, "--shape", SHAPE])
    err = capsys.readouterr().err
    assert rc == 1 and "skipped 1 already complete" in err  # broken still fails
    assert _outputs(out) == ["chrome.exr", "felt.exr", "grey.exr"]
    assert os.stat(os.path.join(out, "grey.exr")).st_mtime_ns == before
    assert tabulate.load(os.path.join(out, "chrome.exr")).shape == (12, 10, 16)
    # --force remakes; another grid is not "complete"
    rc = main(["bake", "chrome", "--out", out, "--shape", SHAPE, "--force"])
    assert rc == 0 and "baked 1, skipped 0" in capsys.readouterr().err
    rc = main(["bake", "chrome", "--out", out, "--shape", "8,8,16"])
    assert rc == 0 and "baked 1" in capsys.readouterr().err


def test_shards_partition_the_batch(tmp_path, capsys):
    ids = ["chrome", "nickel", "pink-felt", "red-fabric", "green-latex"]
    outs = []
    for i in range(2):
        out = str(tmp_path / f"shard{i}")
        assert main(["bake", *ids, "--out", out, "--shape", "6,6,8", "--shard", f"{i}/2"]) == 0
        outs.append(set(_outputs(out)))
    assert outs[0] == {"chrome.exr", "pink-felt.exr", "green-latex.exr"}
    assert outs[1] == {"nickel.exr", "red-fabric.exr"}


def test_merl_output_and_table_sources(tmp_path, capsys):
    out = str(tmp_path / "out")
    assert main(["bake", "white-diffuse-bball", "--out", out, "--format", "merl"]) == 0
    path = os.path.join(out, "white-diffuse-bball.binary")
    assert os.path.getsize(path) == 12 + 3 * 8 * 90 * 90 * 180
    t = tabulate.load(path)
    assert t.shape == (90, 90, 180) and 0.08 < t.values[0, 10, 0, 0] < 0.16
    # a .binary and an .exr table as sources (id = file stem)
    out2 = str(tmp_path / "out2")
    assert main(["bake", path, "--out", out2, "--shape", SHAPE]) == 0
    exr_path = os.path.join(out2, "white-diffuse-bball.exr")
    assert tabulate.load(exr_path).source["file"] == "white-diffuse-bball.binary"
    assert main(["bake", exr_path, "--out", str(tmp_path / "out3"), "--shape", "6,6,8"]) == 0
    capsys.readouterr()
    assert main(["info", path]) == 0
    text = capsys.readouterr().out
    for word in ("shape: 90 x 90 x 180", "channels: R, G, B", "not measured:", "values:",
                 "theta_o =   60 deg", "sha256"):
        assert word in text


def test_parallel_jobs(tmp_path, capsys):
    out = str(tmp_path / "out")
    assert main(["bake", "chrome", "nickel", "--out", out, "--shape", "6,6,8", "--jobs", "2"]) == 0
    assert _outputs(out) == ["chrome.exr", "nickel.exr"]


def test_catalog_resolver_hook(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "_resolvers", [])
    cli.register_resolver(lambda i: {"model": "lambert", "albedo": 0.25} if i == "catalog-grey" else None)
    out = str(tmp_path / "out")
    assert main(["bake", "catalog-grey", "--out", out, "--shape", "6,6,8"]) == 0
    assert tabulate.load(os.path.join(out, "catalog-grey.exr")).source["albedo"] == 0.25


def test_the_brdf_command_takes_catalog_ids(tmp_path):
    """``brdf`` registers the built-in catalog as a resolver: ``white-lambert`` bakes the
    catalog's spec (read here from the package data), and ``chrome`` keeps its meaning of the
    shipped neural fit (the catalog's ``chrome`` is a GGX material)."""
    from importlib import resources

    catalog = json.loads(resources.files("brdf.service").joinpath("data/catalog.json").read_text())
    white = next(e["spec"] for e in catalog["materials"] if e["id"] == "white-lambert")
    out = str(tmp_path / "out")
    assert main(["bake", "white-lambert", "chrome", "--out", out, "--shape", "6,6,8"]) == 0
    assert tabulate.load(os.path.join(out, "white-lambert.exr")).source == white
    assert tabulate.load(os.path.join(out, "chrome.exr")).source["model"] == "nbrdf"


# -- --format rgl ---------------------------------------------------------------------------
#: reduced resolutions of the RGL writer (those of tests/test_rgl.py's round trip, whose errors
#: docs/rgl-format.md states): the defaults take seconds per file
RGL_RES = dict(theta_i=6, ndf_res=48, vndf_res=32, res=16)
RGL_SOURCES = [
    {"id": "ggx-al-aniso", "spec": {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.2,
                                    "alpha_v": 0.4, "ior": "Al"}},
    {"id": "broken", "spec": {"model": "lambert", "albedo": 7}},
]


@pytest.fixture
def rgl_writes(monkeypatch):
    """The RGL writer at :data:`RGL_RES`; returns the options of each call (one per file)."""
    from brdf.tabulate.rgl import write

    real, calls = write.tables, []

    def small(brdf, **options):
        calls.append(options)
        return real(brdf, **{**options, **RGL_RES})

    monkeypatch.setattr(write, "tables", small)
    # one candidate NDF and no refusal at these resolutions: the tests bound the round trip
    monkeypatch.setattr(write, "NDF_CHOICE_ERROR", 1.0)
    monkeypatch.setattr(write, "MAX_WRITE_ERROR", 1.0)
    return calls


def _pairs(n, seed, max_theta=75.0):
    """Two (n, 3) arrays of directions, uniform in solid angle below ``max_theta``."""
    rng = np.random.default_rng(seed)

    def one():
        z = rng.uniform(np.cos(np.radians(max_theta)), 1.0, n)
        phi = rng.uniform(-np.pi, np.pi, n)
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)

    return one(), one()


def _assert_reads_back_as(path, spec, median, l1):
    """``{"model": "rgl", "path": ...}`` is ``spec`` within the writer's interpolation error at
    :data:`RGL_RES` (docs/rgl-format.md, "Round trip"): median relative error of the lit pairs
    and relative L1."""
    from brdf import models

    got, src = models.from_spec({"model": "rgl", "path": path}), models.from_spec(spec)
    assert got.isotropic == src.isotropic and got.channels == src.channels
    l, v = _pairs(20000, 5)
    f, g = got.eval(l, v), src.eval(l, v)
    lit = g[:, 1] > 0.02 * g[:, 1].max()
    assert np.median(np.abs(f[lit] - g[lit]) / g[lit]) < median
    assert np.abs(f - g).sum() / np.abs(g).sum() < l1


def test_rgl_output_reads_back_as_its_source(tmp_path, rgl_writes, capsys):
    """``--format rgl`` writes ``<id>.bsdf`` per source (a catalog id: GGX alpha 0.25 Al), anisotropic
    ones included (which a 3D table refuses), spectral; a bad source fails alone."""
    from brdf.tabulate.rgl import tensor

    path = tmp_path / "m.json"
    path.write_text(json.dumps(RGL_SOURCES))
    out = str(tmp_path / "out")
    assert main(["bake", str(path), "aluminium", "--out", out, "--format", "rgl"]) == 1
    err = capsys.readouterr().err
    assert "baked 2, skipped 0 already complete, failed 1" in err and "lambert.albedo" in err
    assert _outputs(out) == ["aluminium.bsdf", "ggx-al-aniso.bsdf"]
    assert [c.get("spectral") for c in rgl_writes] == [True] * 2  # "broken" fails in its spec
    header = tensor.read_header(os.path.join(out, "ggx-al-aniso.bsdf"))
    assert header["phi_i"].shape == (17,) and "wavelengths" in header and "rgb" in header
    _assert_reads_back_as(os.path.join(out, "aluminium.bsdf"), _catalog_spec("aluminium"), 0.01, 0.03)
    _assert_reads_back_as(os.path.join(out, "ggx-al-aniso.bsdf"), RGL_SOURCES[0]["spec"], 0.01, 0.04)


def _catalog_spec(material_id):
    from importlib import resources

    catalog = json.loads(resources.files("brdf.service").joinpath("data/catalog.json").read_text())
    return next(e["spec"] for e in catalog["materials"] if e["id"] == material_id)


def test_rgl_rerun_skips_complete_files(tmp_path, rgl_writes, capsys):
    """A readable spectral ``.bsdf`` is complete: a rerun skips it, ``--force`` remakes it, a
    damaged one is made again."""
    out = str(tmp_path / "out")
    target = os.path.join(out, "aluminium.bsdf")
    assert main(["bake", "aluminium", "--out", out, "--format", "rgl"]) == 0
    before = os.stat(target).st_mtime_ns
    capsys.readouterr()
    assert main(["bake", "aluminium", "--out", out, "--format", "rgl"]) == 0
    assert "baked 0, skipped 1 already complete" in capsys.readouterr().err
    assert len(rgl_writes) == 1 and os.stat(target).st_mtime_ns == before
    assert main(["bake", "aluminium", "--out", out, "--format", "rgl", "--force"]) == 0
    assert "baked 1, skipped 0" in capsys.readouterr().err and len(rgl_writes) == 2
    with open(target, "r+b") as f:  # truncated: not complete
        f.truncate(os.path.getsize(target) // 2)
    assert main(["bake", "aluminium", "--out", out, "--format", "rgl"]) == 0
    assert "baked 1, skipped 0" in capsys.readouterr().err and len(rgl_writes) == 3
    assert _outputs(out) == ["aluminium.bsdf"]  # no temporary files left
    _assert_reads_back_as(target, _catalog_spec("aluminium"), 0.01, 0.03)


@pytest.mark.parametrize("argv,match", [
    (["bake", "chrome", "--out", "{out}", "--shape", "12,10"], "--shape"),
    (["bake", "chrome", "--out", "{out}", "--shape", "a,b,c"], "--shape"),
    (["bake", "chrome", "--out", "{out}", "--shard", "2/2"], "--shard"),
    (["bake", "chrome", "--out", "{out}", "--shard", "x"], "--shard"),
    (["bake", "chrome", "--out", "{out}", "--jobs", "0"], "--jobs"),
    (["bake", "chrome", "--out", "{out}", "--format", "merl", "--shape", "12,10,16"], "--format merl"),
    (["bake", "chrome", "--out", "{out}", "--format", "rgl", "--shape", "12,10,16"], "--format rgl: not with --shape"),
    (["bake", "chrome", "--out", "{out}", "--format", "rgl", "--max-error", "0.05"], "--format rgl: not with --max-error"),
    (["bake", "chrome", "--out", "{out}", "--format", "rgl", "--theta-h", "linear"], "--format rgl: not with --theta-h"),
    (["bake", "chrome", "--out", "{out}", "--format", "rgl", "--symmetry", "general"], "--format rgl: not with --symmetry"),
    (["info", "{out}/missing.exr"], "missing.exr"),
    (["info", "{out}/notes.txt"], "notes.txt"),
])
def test_usage_errors_exit_2(tmp_path, capsys, argv, match):
    argv = [a.replace("{out}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("brdf: error:") and match in err[0]


_SCRIPT_CHECK = r"""
import json, subprocess, sys
from importlib.metadata import entry_points
(ep,) = [e for e in entry_points(group="console_scripts") if e.name == "brdf"]
main = ep.load()
codes = {}
for argv in (["--help"], ["bake", "--help"], ["info", "--help"], ["fit", "--help"], ["serve", "--help"]):
    try:
        main(argv)
    except SystemExit as e:
        codes[" ".join(argv)] = e.code
print(json.dumps({"value": ep.value, "codes": codes, "torch": "torch" in sys.modules}))
"""


def test_the_console_script_and_its_commands_answer_help():
    """The installed ``brdf`` entry point: every command's --help exits 0, and neither
    --help imports torch (needed only to train)."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", _SCRIPT_CHECK], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["value"] == "brdf.service.cli:main"
    assert set(got["codes"].values()) == {0} and len(got["codes"]) == 5
    assert not got["torch"]
    for command in ("bake", "info", "fit", "serve"):
        assert command in out.stdout
