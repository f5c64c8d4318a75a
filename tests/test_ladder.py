"""The representation ladder (brdf.tabulate.ladder) and ``brdf tradeoff``.

Small pair counts and tiny rungs only: the figures' values are checked against independent
facts (a constant BRDF is tabulated exactly; refining a grid lowers the error of a smooth
model; a Pareto front checked by brute force), never against timings.
"""

from __future__ import annotations

import json
import math
import os
import struct

import numpy as np
import pytest

from brdf import models
from brdf.tabulate import ladder, metrics
from brdf.tabulate.ladder import LadderResult, Rung, RungResult

LAMBERT = {"model": "lambert", "albedo": 0.8}
GGX = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Cu"}
#: the smallest measurements that still exercise every figure
SMALL = dict(pairs=1 << 14, rate_pairs=1024, repeats=1, eta_samples=512, image_size=16)
PNG = b"\x89PNG\r\n\x1a\n"


def _tables(spec, shapes, lookups=("linear",)):
    names = {"table-{}x{}x{}-{}".format(*s, i) for s in shapes for i in lookups}
    return [r for r in ladder.default_rungs(spec) if r.name in names]


def test_default_rungs_cover_the_ladder():
    analytic = ladder.default_rungs(GGX)
    names = [r.name for r in analytic]
    assert names[0] == "exact" and len(set(names)) == len(names)
    tables = [r for r in analytic if r.kind == "table"]
    assert {tuple(r.params["shape"]) for r in tables} >= {(16, 16, 32), (90, 90, 180)}
    assert len({tuple(r.params["shape"]) for r in tables}) >= 4
    assert {r.params["interpolation"] for r in tables} == {"nearest", "linear"}
    assert {tuple(r.params["hidden"]) for r in analytic if r.kind == "neural"} == {(8, 8), (21, 21), (64, 64)}
    assert any(r.kind == "adaptive" for r in analytic)
    measured = ladder.default_rungs({"model": "nbrdf", "material": "chrome"})
    assert measured[0].name == "reference" and any(r.kind == "analytic-fit" for r in measured)
    assert not any(r.kind == "analytic-fit" for r in analytic)
    for r in analytic + measured:  # a rung that cannot be built says why
        assert r.skip is None or (isinstance(r.skip, str) and r.skip)


def test_select_rungs_by_name_and_kind():
    rungs = ladder.default_rungs(GGX)
    got = ladder.select_rungs(rungs, ["exact", "neural"])
    assert [r.name for r in got] == ["exact", "neural-8x8", "neural-21x21", "neural-64x64"]
    with pytest.raises(ValueError, match="unknown rung 'table-7x7x7-linear'"):
        ladder.select_rungs(rungs, ["table-7x7x7-linear"])


def test_lambert_tables_have_no_error():
    """A constant f is held exactly by every bin, below-horizon bins included (a bake
    fills them with the nearest value above the horizon): E is 0 with the nearest bin,
    and 0 to float32 rounding (the linear lookup's packed array) with the linear one."""
    shapes = ((16, 16, 32), (32, 32, 64))
    rungs = [ladder.default_rungs(LAMBERT)[0]] + _tables(LAMBERT, shapes, ("nearest", "linear"))
    result = ladder.run_ladder(LAMBERT, rungs, **SMALL)
    errors = {r.name: r.error for r in result.rungs}
    assert errors["exact"] == 0.0
    for s in shapes:
        assert errors["table-{}x{}x{}-nearest".format(*s)] == 0.0
        assert errors["table-{}x{}x{}-linear".format(*s)] < 2.0 ** -23
    wi, wo = metrics.random_pairs(1 << 14, seed=3)
    interior = (wi[:, 2] > 0.3) & (wo[:, 2] > 0.3)
    exact = 0.8 / math.pi
    for s in shapes:
        for lookup in ("nearest", "linear"):
            table = models.from_spec({"model": "table", "source": LAMBERT, "shape": list(s),
                                      "interpolation": lookup})
            f = table.eval(wi[interior], wo[interior])
            np.testing.assert_allclose(f, exact, rtol=1e-6)


def test_error_falls_as_the_grid_grows():
    shapes = ((16, 16, 32), (32, 32, 64), (45, 45, 90))
    result = ladder.run_ladder(GGX, _tables(GGX, shapes, ("nearest", "linear")), **SMALL)
    for lookup in ("nearest", "linear"):
        e = [next(r.error for r in result.rungs if r.name == "table-{}x{}x{}-{}".format(*s, lookup))
             for s in shapes]
        assert e[0] > e[1] > e[2] > 0, (lookup, e)
    lin = [r.error for r in result.rungs if r.name.endswith("linear")]
    near = [r.error for r in result.rungs if r.name.endswith("nearest")]
    assert all(a < b for a, b in zip(lin, near))  # the linear lookup beats the nearest bin


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0


def _tiny_neural(ctx):
    return ladder._build_neural(ctx, (4, 4), epochs=1, samples=2048)


def test_every_figure_present_and_finite_in_the_json():
    rungs = [ladder.default_rungs(GGX)[0]] + _tables(GGX, [(16, 16, 32)])
    pytest.importorskip("torch")
    rungs.append(Rung("neural-4x4", "neural", _tiny_neural, {"hidden": [4, 4]}))
    rungs.append(Rung("never-built", "adaptive", _tiny_neural, skip="not available here"))
    result = ladder.run_ladder(GGX, rungs, material_id="ggx", **SMALL)
    data = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert data["material"] == "ggx" and data["measured"] is False
    assert [r["name"] for r in data["rungs"]] == [r.name for r in rungs]
    for r in data["rungs"][:-1]:
        for key in ("build_s", "eval_rate", "pdf_rate", "sample_rate", "memory_bytes", "disk_bytes", "error",
                    "image_error"):
            assert _finite(r[key]), (r["name"], key, r[key])
        assert r["eval_rate"] > 0 and r["disk_bytes"] > 0
        assert set(r["eta"]) == {"0", "30", "60", "80"}
        assert all(_finite(v) and v <= 1 + 1e-12 for v in r["eta"].values())
        assert r["spec"] is not None
    assert data["rungs"][0]["error"] == 0.0 and data["rungs"][0]["image_error"] == 0.0
    assert data["rungs"][-1]["skipped"] == "not available here" and data["rungs"][-1]["error"] is None
    neural = data["rungs"][2]
    assert neural["spec"]["model"] == "neural" and neural["memory_bytes"] > 0
    assert neural["info"]["budget"]["time_budget_s"] == ladder.NEURAL_TIME_BUDGET_S
    table = data["rungs"][1]
    assert table["memory_bytes"] >= 16 * 16 * 32 * 3 * 8  # at least its float64 values
    assert data["pareto"] and set(data["pareto"]) <= {r["name"] for r in data["rungs"]}
    assert set(data["fastest_within"]) == set(data["fastest_built_within"]) == {"0.01", "0.001"}
    assert data["fastest_within"]["0.001"] == "exact" and "exact" in data["pareto"]  # the only E <= 0.1 %
    assert "exact" not in data["pareto_built"] and data["pareto_built"]
    assert {"build", "measure", "images", "service", "total"} <= set(data["seconds"])


def _synthetic(points, kinds) -> LadderResult:
    rungs = [RungResult(f"r{i}", k, {}, eval_rate=1.0 / t, error=e) for i, ((t, e), k) in enumerate(zip(points, kinds))]
    return LadderResult("m", "", False, {}, rungs, {})


def _brute_front(points, keep) -> set[int]:
    """Rungs (of those in ``keep``) no other such rung matches-or-beats in both time and E
    while beating it in one."""
    out = set()
    for i in keep:
        t, e = points[i]
        if not any(points[j][0] <= t and points[j][1] <= e and (points[j][0] < t or points[j][1] < e)
                   for j in keep if j != i):
            out.add(i)
    return out


@pytest.mark.parametrize("seed", range(25))
def test_pareto_front_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 30))
    # few distinct values, so that ties in time, in E and in both occur
    t = rng.integers(1, 8, n).astype(float) * 1e-8
    e = rng.integers(0, 8, n).astype(float) * 1e-3
    kinds = ["exact" if k == 0 else "table" for k in rng.integers(0, 4, n)]
    result = _synthetic(list(zip(t, e)), kinds)
    points = [(1.0 / r.eval_rate, r.error) for r in result.rungs]  # as the front sees them
    front = ladder.pareto_front(result)
    assert set(front) == _brute_front(points, range(n))
    assert len(front) == len(set(front))
    built = ladder.pareto_front(result, built_only=True)
    assert set(built) == _brute_front(points, [i for i in range(n) if kinds[i] != "exact"])
    best = ladder.fastest_within(result, 3e-3)
    ok = [i for i, (_, ei) in enumerate(points) if ei <= 3e-3]
    if ok:
        assert best.eval_rate == max(result.rungs[i].eval_rate for i in ok)
    else:
        assert best is None


def test_catalog_and_measured_sources_resolve(monkeypatch):
    from brdf.service.cli import catalog_resolver
    from brdf.tabulate import cli

    monkeypatch.setattr(cli, "_resolvers", [catalog_resolver])  # as the brdf command registers it
    sources = dict(ladder.resolve_sources(["merl-chrome", "copper-cook-torrance", "chrome"]))
    chrome = ladder.material(sources["merl-chrome"], "merl-chrome")
    assert chrome.measured and chrome.reference_spec == {"model": "nbrdf", "material": "chrome"}
    assert "packaged neural fit" in chrome.note
    ct = ladder.material(sources["copper-cook-torrance"], "copper-cook-torrance")
    assert not ct.measured and ct.reference_spec["model"] == "cook-torrance"
    assert ladder.material(sources["chrome"]).measured  # the shipped fit's id (cli resolvers)
    with pytest.raises(ValueError, match="unknown material id"):
        ladder.resolve_sources(["no-such-material"])


# -- the command ----------------------------------------------------------------------------
def _main(argv):
    from brdf.service.cli import main

    return main(argv)


def _png_size(path) -> tuple[int, int]:
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == PNG and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def test_tradeoff_writes_markdown_json_and_plots(tmp_path, capsys):
    out = tmp_path / "out"
    spec = tmp_path / "grey.json"
    spec.write_text(json.dumps({"id": "grey", "spec": LAMBERT}))
    rc = _main(["tradeoff", str(spec), "--quick", "--out", str(out), "--json", "--pairs", "4096",
                "--rungs", "exact", "table-16x16x32-linear"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert sorted(os.listdir(out)) == ["tradeoff-grey-spheres.png", "tradeoff-grey.png", "tradeoff.json",
                                       "tradeoff.md"]
    md = (out / "tradeoff.md").read_text()
    assert "### grey" in md and "table-16x16x32-linear" in md and "fastest within 1 %" in md
    data = json.loads((out / "tradeoff.json").read_text())
    assert [r["name"] for r in data[0]["rungs"]] == ["exact", "table-16x16x32-linear"]
    assert json.loads(captured.out) == data  # --json: the same figures on stdout
    for name in ("tradeoff-grey.png", "tradeoff-grey-spheres.png"):
        w, h = _png_size(out / name)
        assert w >= 200 and h >= 200
        assert (out / name).stat().st_size > 5000
    assert "tradeoff: grey: [2/2] table-16x16x32-linear" in captured.err  # progress on stderr


def _raising(exc):
    def build(ctx):
        raise exc
    return build


@pytest.mark.parametrize("exc, status", [(RuntimeError("planted failure"), 1), (KeyboardInterrupt(), 130)])
def test_failed_or_interrupted_run_leaves_no_file(tmp_path, monkeypatch, capsys, exc, status):
    real = ladder.default_rungs

    def rungs(*args, **kwargs):
        good = [r for r in real(*args, **kwargs) if r.name in ("exact", "table-16x16x32-linear")]
        return good[:1] + [Rung("boom", "table", _raising(exc))] + good[1:]

    monkeypatch.setattr(ladder, "default_rungs", rungs)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("not ours")
    rc = _main(["tradeoff", "white-lambert", "--quick", "--out", str(out), "--pairs", "4096"])
    err = capsys.readouterr().err
    assert rc == status
    assert "nothing written" in err.strip().splitlines()[-1]
    assert sorted(os.listdir(out)) == ["keep.txt"]


def test_failure_while_writing_leaves_no_file(tmp_path, monkeypatch):
    result = ladder.run_ladder(LAMBERT, [ladder.default_rungs(LAMBERT)[0]], **SMALL)

    def broken(res, path):
        with open(path, "wb") as f:
            f.write(PNG)  # half a file, then the failure
        raise OSError("disk full")

    monkeypatch.setattr(ladder, "plot_spheres", broken)
    with pytest.raises(OSError, match="disk full"):
        ladder.write_outputs([result], tmp_path)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv, message", [
    (["no-such-material"], "unknown material id"),
    (["white-lambert", "--rungs", "table-3x3x3-linear"], "unknown rung"),
    (["white-lambert", "--pairs", "10"], "--pairs"),
    (["missing.binary"], "no such file"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    rc = _main(["tradeoff", *argv, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and message in err[0]
    assert not out.exists()


def test_terminated_run_leaves_no_file_and_no_temporary(tmp_path):
    """SIGTERM in the middle of a neural fit: exit 130, no output, the rung files removed."""
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("torch")
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "brdf.service.cli", "tradeoff", "white-lambert", "--out", str(out),
                             "--rungs", "exact", "neural-64x64", "--pairs", "4096"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(tmp)})
    try:
        deadline = time.monotonic() + 240
        seen = []
        for line in proc.stderr:  # progress lines, until the fit starts
            seen.append(line)
            if "neural-64x64: build" in line or time.monotonic() > deadline:
                break
        assert any("neural-64x64: build" in line for line in seen), seen
        assert any(p.name.startswith("brdf-ladder-") for p in tmp.iterdir())  # the run's own folder
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=120)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, rest
    assert "interrupted; nothing written" in rest
    assert not out.exists() or os.listdir(out) == []
    assert os.listdir(tmp) == []


def test_service_rates_of_the_same_representations():
    """``service=True``: a ``brdf serve`` subprocess holds every rung (the table by its saved
    EXR file) and answers as the in-process representation does, to float32 rounding."""
    from brdf.service.rates import measure_service

    ladder.register_service_rates(measure_service)
    rungs = [ladder.default_rungs(GGX)[0]] + _tables(GGX, [(16, 16, 32)], ("nearest",))
    result = ladder.run_ladder(GGX, rungs, service=True, **SMALL)
    for r in result.rungs:
        assert set(r.service) == {"eval", "pdf", "sample", "eval_difference"}
        assert all(_finite(r.service[k]) and r.service[k] > 0 for k in ("eval", "pdf", "sample"))
        assert r.service["eval_difference"] < 1e-5, r.name
    assert "service eval / pdf / sample M/s" in ladder.markdown([result])


def test_service_rates_without_the_service_layer_say_so(monkeypatch):
    monkeypatch.setattr(ladder, "_service_rates", None)
    with pytest.raises(RuntimeError, match="service rates need the service layer"):
        ladder.run_ladder(LAMBERT, [ladder.default_rungs(LAMBERT)[0]], service=True, **SMALL)


def test_rung_names_may_belong_to_either_kind_of_material(tmp_path):
    """``--rungs exact`` with an analytic and a measured material: the measured one has no
    ``exact`` rung, which is not an error (a name on no ladder at all is)."""
    out = tmp_path / "out"
    rc = _main(["tradeoff", "white-lambert", "merl-pink-felt", "--quick", "--out", str(out), "--pairs", "4096",
                "--rungs", "exact", "reference"])
    assert rc == 0
    data = json.loads((out / "tradeoff.json").read_text())
    assert [[r["name"] for r in m["rungs"]] for m in data] == [["exact"], ["reference"]]
