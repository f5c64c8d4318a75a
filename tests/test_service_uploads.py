"""Uploads through the service: every EXR, MERL and ONNX file is checked before it becomes a
material, refusals leave nothing in the data folder and name the upload (never a server
path), no answer shows a server path, uploads stay within the data quota and are private to
the service's user, and every cache of built tables counts against the memory budget.

Files are small and made here: tables with the project's own EXR and MERL writers (read back
against the values written), ONNX graphs with ``onnx.helper`` (a fit as
``brdf.tabulate.neural.onnx_export`` builds it, answered against the same network evaluated
by the package's own MLP kernel, and a Loop that would run 2^62 times)."""

from __future__ import annotations

import asyncio
import fcntl
import json
import os
import re
import stat
import threading

import numpy as np
import OpenEXR
import pytest
from fastapi.testclient import TestClient
from onnx import TensorProto, helper, numpy_helper

from brdf import models
from brdf.service import uploads
from brdf.service.app import create_app
from brdf.service.catalog import Catalog, Entry, MaterialExists, MemoryCache, check_request_spec, estimate_nbytes
from brdf.service.catalog import cache as cache_module
from brdf.service.catalog.entries import MAX_SPEC_DEPTH, MAX_TABLE_VALUES
from brdf.service.compute import MAX_TABLE_CELLS
from brdf.service.deps import get_catalog
from brdf.service.settings import Settings
from brdf.tabulate.neural import nbrdf, onnx_export
from brdf.tabulate.tables import exr
from brdf.tabulate.tables.table import HalfAngleTable

from hostile import loop_body

TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SHAPE = (6, 5, 8)


# -- files --------------------------------------------------------------------------------
def table_values(channels: int = 3, seed: int = 1) -> np.ndarray:
    """Values exactly representable in float32 (an EXR stores FLOAT)."""
    return np.random.default_rng(seed).random(SHAPE + (channels,)).astype(np.float32).astype(np.float64)


def exr_bytes(tmp_path, values) -> bytes:
    path = tmp_path / "made.exr"
    HalfAngleTable(values).save(path)
    return path.read_bytes()


def merl_written(values) -> bytes:
    """The bytes the MERL writer writes for ``values`` (90 x 90 x 180 RGB, 1/sr)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "m.binary")
        HalfAngleTable(values).save(path)
        with open(path, "rb") as f:
            return f.read()


def fit_bytes(material: str = "chrome") -> bytes:
    return onnx_export.build_model(nbrdf.load_weights(material), {"source": {"model": "nbrdf"}}).SerializeToString()


def loop_fit_bytes() -> bytes:
    """A fit with a Loop of 2^62 iterations added (built with ``onnx.helper``)."""
    model = onnx_export.build_model(nbrdf.load_weights("chrome"), {"source": {"model": "nbrdf"}})
    body = loop_body()
    model.graph.node.append(helper.make_node("Loop", ["M", "cond", "v0"], ["spin"], body=body))
    model.graph.initializer.extend([numpy_helper.from_array(np.array(1 << 62, np.int64), "M"),
                                    numpy_helper.from_array(np.array(True), "cond"),
                                    numpy_helper.from_array(np.array(0, np.float32), "v0")])
    return model.SerializeToString()


def wide_exr_bytes(tmp_path, channels: int = 1024) -> bytes:
    """An EXR table declaring ``channels`` channels (the OpenEXR binding writes it)."""
    path = tmp_path / "wide.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "brdfFormat": exr.FORMAT,
              "brdfShape": np.array([1, 4, 5], np.int32), "brdfThetaHalf": "sqrt",
              "brdfChannels": ",".join(f"c{i}" for i in range(channels))}
    OpenEXR.File(header, {f"c{i}": np.zeros((4, 5), np.float32) for i in range(channels)}).write(str(path))
    return path.read_bytes()


def hemisphere(rng, n):
    w = rng.normal(size=(n, 3))
    w[:, 2] = np.abs(w[:, 2]) + 0.05
    return w / np.linalg.norm(w, axis=1, keepdims=True)


# -- the service --------------------------------------------------------------------------
@pytest.fixture
def data_dir(tmp_path):
    return tmp_path / "data"


def make_client(data_dir, **kw):
    settings = Settings(builtin=False, api_token=TOKEN, data_dir=str(data_dir), **kw)
    return TestClient(create_app(settings))


@pytest.fixture
def client(data_dir):
    with make_client(data_dir) as c:
        yield c


def upload(client, material_id, filename, data, description=""):
    return client.post("/v1/materials", data={"id": material_id, "description": description},
                       files={"file": (filename, data)}, headers=AUTH)


def stored_files(data_dir) -> list[str]:
    """The names in the uploads folder other than its quota lock."""
    folder = data_dir / "files"
    return sorted(p.name for p in folder.iterdir() if p.name != ".quota.lock") if folder.is_dir() else []


def records(data_dir) -> list[str]:
    folder = data_dir / "materials"
    return sorted(p.name for p in folder.glob("*.json")) if folder.is_dir() else []


def strings(obj):
    """Every string in a JSON document, keys included."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield k
            yield from strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from strings(v)
    elif isinstance(obj, str):
        yield obj


ABSOLUTE = re.compile(r"(^|[\s'\"(=:])(/|[A-Za-z]:\\)[^\s'\"]*[/\\]")


def assert_no_server_path(text: str, data_dir) -> None:
    assert str(data_dir) not in text
    assert str(data_dir.parent) not in text
    for s in strings(json.loads(text)) if text[:1] in "[{" else [text]:
        assert not ABSOLUTE.search(s), s


# -- accepted uploads answer what their files hold ------------------------------------------
def test_an_exr_upload_answers_its_table(client, tmp_path, rng):
    values = table_values()
    r = upload(client, "t-exr", "table.exr", exr_bytes(tmp_path, values))
    assert r.status_code == 201, r.text
    assert r.json()["channels"] == 3
    wi, wo = hemisphere(rng, 40), hemisphere(rng, 40)
    got = np.array(client.post("/v1/materials/t-exr/eval", json={"wi": wi.tolist(), "wo": wo.tolist()}).json()["value"])
    want = HalfAngleTable(values).eval(wi, wo)  # the same values, never written or read
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-7)


def test_a_merl_upload_uses_the_merl_scales(client):
    """A constant table written by the MERL writer reads back as its 1/sr values."""
    f = 300.0 * np.array([1.0, 1.15, 1.66]) / 1500.0
    r = upload(client, "t-merl", "gold.binary", merl_written(np.broadcast_to(f, (90, 90, 180, 3)).copy()))
    assert r.status_code == 201, r.text
    got = client.post("/v1/materials/t-merl/eval", json={"wi": [[0.3, 0.1, 0.9]], "wo": [[-0.2, 0.4, 0.8]]}).json()
    np.testing.assert_allclose(got["value"][0], f, rtol=1e-6)  # answers are float32


def test_an_onnx_fit_answers_as_the_network_it_holds(client, rng):
    """onnxruntime on the uploaded graph against the package's MLP kernel on the same weights."""
    data = fit_bytes("chrome")
    r = upload(client, "t-onnx", "chrome.onnx", data)
    assert r.status_code == 201, r.text
    entry = client.app.state.catalog.entry("t-onnx")
    assert entry.nbytes >= len(data)  # the runtime's weights, outside numpy, count in the budget
    wi, wo = hemisphere(rng, 64), hemisphere(rng, 64)
    got = np.array(client.post("/v1/materials/t-onnx/eval", json={"wi": wi.tolist(), "wo": wo.tolist()}).json()["value"])
    want = models.from_spec({"model": "nbrdf", "material": "chrome"}).eval(wi, wo)
    np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-6)


def test_uploaded_files_are_private_to_the_service_user(client, data_dir, tmp_path):
    assert upload(client, "private", "t.exr", exr_bytes(tmp_path, table_values())).status_code == 201
    (name,) = stored_files(data_dir)
    assert stat.S_IMODE((data_dir / "files" / name).stat().st_mode) == 0o600
    assert stat.S_IMODE((data_dir / "files").stat().st_mode) == 0o700


# -- refusals: 4xx naming the upload, nothing left behind ---------------------------------
@pytest.mark.parametrize("filename, make, status, needle", [
    ("wide.exr", lambda tmp: wide_exr_bytes(tmp), 413, r"^wide\.exr: 1024 channels, at most 64"),
    ("cut.exr", lambda tmp: b"\x76\x2f\x31\x01" + b"\x02\x00\x00\x00channels\x00", 422, r"^cut\.exr: "),
    ("spin.onnx", lambda tmp: loop_fit_bytes(), 422, r"^spin\.onnx: node 'Loop' is control flow"),
    ("junk.onnx", lambda tmp: b"\xff" * 500, 422, r"^junk\.onnx: not a readable ONNX file"),
    ("nan.binary", lambda tmp: np.array([90, 90, 180], "<i4").tobytes()
     + np.full(3 * 90 * 90 * 180, np.nan, "<f8").tobytes(), 422, r"^nan\.binary: invalid MERL content"),
    ("/srv/secret/dir/x.exr", lambda tmp: b"\x76\x2f\x31\x01" + b"\x00" * 40, 422, r"^x\.exr: "),
])
def test_hostile_uploads_are_refused_naming_the_upload(client, data_dir, tmp_path, filename, make, status, needle):
    r = upload(client, "hostile", filename, make(tmp_path))
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert re.search(needle, detail), detail
    assert_no_server_path(detail, data_dir)
    assert "/srv" not in detail
    assert stored_files(data_dir) == [] and records(data_dir) == []
    assert client.get("/v1/materials/hostile").status_code == 404
    assert client.get("/healthz").status_code == 200


def test_a_file_that_fails_to_become_a_material_is_removed(client, data_dir, tmp_path, monkeypatch):
    """Checked and in place, then refused by the catalog (another worker took the id)."""
    def refuse(material_id, spec, *a, **k):
        assert os.path.isfile(spec["path"])
        raise MaterialExists(f"material {material_id!r} exists already")

    monkeypatch.setattr(client.app.state.catalog, "add", refuse)
    r = upload(client, "taken", "b.exr", exr_bytes(tmp_path, table_values()))
    assert r.status_code == 409
    assert stored_files(data_dir) == []


# -- no server path in any answer -----------------------------------------------------------
def test_no_answer_shows_a_server_path(client, data_dir, tmp_path):
    data = exr_bytes(tmp_path, table_values())
    assert upload(client, "shown", "C:\\Users\\me\\scans\\gold.exr", data).status_code == 201
    assert upload(client, "shown-fit", "fits/chrome.onnx", fit_bytes()).status_code == 201
    detail = client.get("/v1/materials/shown")
    assert detail.status_code == 200
    assert_no_server_path(detail.text, data_dir)
    assert detail.json()["spec"] == {"model": "table", "file": {"name": "gold.exr", "format": "exr",
                                                                "bytes": len(data), "channels": 3}}
    fit = client.get("/v1/materials/shown-fit").json()
    assert fit["spec"]["file"]["name"] == "chrome.onnx" and fit["spec"]["model"] == "neural"
    listing = client.get("/v1/materials")
    assert_no_server_path(listing.text, data_dir)
    assert {m["id"] for m in listing.json()} == {"shown", "shown-fit"}
    # an exported table records its source by name only, baked (neural) or saved as it is
    for material_id, shape in (("shown-fit", "8,8,16"), ("shown", None)):
        params = {"format": "exr"} if shape is None else {"format": "exr", "shape": shape}
        table = client.get(f"/v1/materials/{material_id}/table", params=params)
        assert table.status_code == 200
        assert str(data_dir).encode() not in table.content and b"/files/" not in table.content
    # errors: a scene that cannot rebuild the upload with wavelengths, a duplicate id
    for r in (client.post("/v1/scenes", json={"materials": ["shown"], "channels": [450, 550, 650]}),
              upload(client, "shown", "again.exr", data),
              client.get("/v1/materials/shown/table", params={"shape": "90.0,90,180"}),
              client.delete("/v1/materials/nope", headers=AUTH)):
        assert 400 <= r.status_code < 500, r.text
        assert_no_server_path(r.text, data_dir)


def test_a_catalog_file_s_paths_are_shown_by_name_and_build_errors_too(tmp_path):
    """An operator's catalog entry naming a file: its name is shown, never its folders, also
    when the file cannot be read."""
    good = tmp_path / "tables" / "good.exr"
    good.parent.mkdir()
    HalfAngleTable(table_values()).save(good)
    catalog = Catalog([{"id": "good", "spec": {"model": "table", "path": str(good)}, "origin": "file"},
                       {"id": "gone", "spec": {"model": "table", "path": str(tmp_path / "tables" / "gone.exr")},
                        "origin": "file"}])
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_catalog] = lambda: catalog
    with TestClient(app) as c:
        r = c.get("/v1/materials/good")
        assert r.status_code == 200 and r.json()["spec"] == {"model": "table", "file": {"name": "good.exr"}}
        assert str(tmp_path) not in r.text
        r = c.post("/v1/materials/gone/eval", json={"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]})
        assert r.status_code == 422 and "gone.exr" in r.json()["detail"]
        assert str(tmp_path) not in r.text


# -- the data quota -----------------------------------------------------------------------
def test_uploads_past_the_data_quota_are_507_and_leave_nothing(data_dir, tmp_path):
    first, second = exr_bytes(tmp_path, table_values(seed=1)), exr_bytes(tmp_path, table_values(seed=2))
    quota_mb = (len(first) + len(second) // 2) / 2**20  # room for one file only
    with make_client(data_dir, data_max_mb=quota_mb) as c:
        assert upload(c, "one", "one.exr", first).status_code == 201
        kept = stored_files(data_dir)
        r = upload(c, "two", "two.exr", second)
        assert r.status_code == 507
        detail = r.json()["detail"]
        assert detail.startswith("two.exr: ") and "BRDF_DATA_MAX_MB" in detail and f"{len(first)} bytes" in detail
        assert stored_files(data_dir) == kept and c.get("/v1/materials/two").status_code == 404
        assert c.delete("/v1/materials/one", headers=AUTH).status_code == 204
        assert upload(c, "two", "two.exr", second).status_code == 201  # room again


def test_the_quota_counts_uploads_being_checked(tmp_path):
    """A second upload while the first is still being checked finds its file counted."""
    folder = tmp_path / "files"
    in_check, release = threading.Event(), threading.Event()

    def slow_check(path, fmt, name):
        in_check.set()
        assert release.wait(30)
        return {"channels": 3}

    result = {}
    first = threading.Thread(target=lambda: result.setdefault(
        "first", uploads.store_checked(b"a" * 600, "exr", "a.exr", folder, 1000, check=slow_check)))
    first.start()
    assert in_check.wait(30)
    with pytest.raises(uploads.QuotaExceeded, match="^b.exr: 600 bytes do not fit .* 600 bytes of uploads"):
        uploads.store_checked(b"b" * 600, "exr", "b.exr", folder, 1000, check=lambda *a: {"channels": 3})
    release.set()
    first.join(30)
    stored = result["first"]
    assert stored.path.read_bytes() == b"a" * 600 and stored.upload == {"name": "a.exr", "format": "exr",
                                                                        "bytes": 600, "channels": 3}
    assert sorted(p.name for p in folder.iterdir() if p.name != ".quota.lock") == [stored.path.name]


def test_a_temporary_file_whose_writer_died_is_not_counted(tmp_path):
    folder = tmp_path / "files"
    folder.mkdir()
    (folder / ".dead.exr.part").write_bytes(b"x" * 700)  # nobody holds its lock
    alive = folder / ".alive.exr.part"
    alive.write_bytes(b"y" * 50)
    fd = os.open(alive, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    (folder / "kept.exr").write_bytes(b"z" * 10)
    try:
        assert uploads.usage(folder) == 60
    finally:
        os.close(fd)
    assert not (folder / ".dead.exr.part").exists() and alive.exists()


def test_a_refused_check_removes_its_temporary_file(tmp_path):
    folder = tmp_path / "files"

    def refuse(path, fmt, name):
        assert path.exists() and stat.S_IMODE(path.stat().st_mode) == 0o600
        raise ValueError(f"{name}: no")

    with pytest.raises(ValueError, match="^x.exr: no$"):
        uploads.store_checked(b"data", "exr", "x.exr", folder, 1 << 20, check=refuse)
    assert [p.name for p in folder.iterdir() if p.name != ".quota.lock"] == []


@pytest.mark.parametrize("given, shown", [
    ("gold.exr", "gold.exr"), ("/etc/passwd", "passwd"), ("C:\\x\\y.binary", "y.binary"), ("..", "upload"),
    ("", "upload"), (None, "upload"), ("a\nb\x00c.onnx", "abc.onnx"), ("n" * 300, "n" * uploads.MAX_NAME),
])
def test_display_names_are_names_only(given, shown):
    assert uploads.display_name(given) == shown


# -- off the event loop -------------------------------------------------------------------
def test_checks_builds_and_first_queries_of_uploads_run_off_the_event_loop(client, monkeypatch, rng):
    """The check (its ONNX child included), the build and the first evaluations of an uploaded
    neural material all run where no event loop runs (a worker thread)."""
    seen = []

    def on_loop() -> bool:
        try:
            asyncio.get_running_loop()
        except RuntimeError:
            return False
        return True

    from brdf.tabulate import checks
    from brdf.tabulate.neural import onnx_model

    def spy(name, fn):
        def wrapped(*a, **k):
            seen.append((name, on_loop()))
            return fn(*a, **k)
        return wrapped

    monkeypatch.setattr(checks, "check_material_file", spy("check", checks.check_material_file))
    monkeypatch.setattr(models, "from_spec", spy("build", models.from_spec))
    monkeypatch.setattr(onnx_model.NeuralBRDF, "run", spy("run", onnx_model.NeuralBRDF.run))
    assert upload(client, "loopless", "fit.onnx", fit_bytes()).status_code == 201
    client.app.state.catalog.cache.drop(client.app.state.catalog.entry("loopless"))  # rebuilt by the query
    w = hemisphere(rng, 4).tolist()
    assert client.post("/v1/materials/loopless/eval", json={"wi": w, "wo": w}).status_code == 200
    assert client.get("/v1/materials/loopless").status_code == 200
    names = {n for n, _ in seen}
    assert {"check", "build", "run"} <= names, seen
    assert not any(loop for _, loop in seen), seen


# -- table shapes -------------------------------------------------------------------------
BAKE = {"model": "lambert", "albedo": 0.5}


@pytest.mark.parametrize("spec, needle", [
    ({"model": "table", "source": BAKE, "shape": [90.0, 90, 180]}, r"spec\.shape: expected three integers"),
    ({"model": "table", "source": BAKE, "shape": [True, 90, 180]}, r"spec\.shape: expected three integers"),
    ({"model": "table", "source": BAKE, "shape": [8, 8]}, r"spec\.shape: expected three integers"),
    ({"model": "table", "source": BAKE, "shape": [8, 0, 8]}, r"spec\.shape: .* must be positive"),
    ({"model": "table", "source": BAKE, "shape": [1e9, 1, 1]}, r"spec\.shape: expected three integers"),
    ({"model": "table", "source": BAKE, "shape": [1 << 40, 1, 1]}, rf"more than {MAX_TABLE_CELLS} cells"),
    ({"model": "table", "source": json.dumps({"model": "table", "path": "/etc/passwd"})},
     r"spec\.source\.path: file paths are not accepted"),
    ({"model": "table", "source": json.dumps({"model": "table", "source": BAKE, "shape": [2048, 1024, 1024]})},
     r"spec\.source\.shape: .* more than"),
    ({"model": "table", "source": {"model": "table", "source": BAKE, "shape": [180, 90, 180]}, "shape": [180, 90, 200]},
     rf"spec: its tables hold {(180 * 90 * 180 + 180 * 90 * 200) * 3} values .* more than {MAX_TABLE_VALUES}"),
    ({"model": "table", "source": {**BAKE, "wavelengths": [400 + 5 * i for i in range(40)]}},
     rf"spec: its tables hold {90 * 90 * 180 * 40} values"),
])
def test_table_shapes_are_integers_and_capped_before_anything_is_built(spec, needle, monkeypatch):
    def never(*a, **k):
        raise AssertionError("built")

    monkeypatch.setattr(models, "from_spec", never)
    with pytest.raises(ValueError, match=needle):
        check_request_spec(spec)


def test_default_shapes_count_and_deep_nesting_is_refused():
    nested = BAKE
    for _ in range(5):  # five bakes of the default 90 x 90 x 180 RGB grid (four fit)
        nested = {"model": "table", "source": nested}
    with pytest.raises(ValueError, match=f"hold {5 * 90 * 90 * 180 * 3} values"):
        check_request_spec(nested)
    check_request_spec({"model": "table", "source": {"model": "table", "source": BAKE}})  # two fit
    deep = {"model": "lambert", "albedo": 0.5}
    for _ in range(MAX_SPEC_DEPTH):
        deep = {"model": "mix", "parts": [deep]}
    with pytest.raises(ValueError, match="nested more than"):
        check_request_spec(deep)


def test_float_shapes_over_http_are_422(client):
    for shape in ([90.0, 90, 180], [1e12, 1, 1]):
        r = client.post("/v1/materials", json={"id": "f", "spec": {"model": "table", "source": BAKE, "shape": shape}},
                        headers=AUTH)
        assert r.status_code == 422 and "spec.shape" in r.json()["detail"], r.text
    for shape in ("90.0,90,180", "\u0661,2,3", "1024,1024,1024"):
        r = client.get("/v1/materials/f/table", params={"shape": shape})
        assert r.status_code in (404, 422)


# -- caches under the budget ----------------------------------------------------------------
class Held:
    """A stand-in BRDF holding ``n`` bytes."""

    def __init__(self, n: int):
        self.a = np.zeros(n, np.uint8)


def held_entry(cache: MemoryCache, material_id: str, n: int) -> Entry:
    entry = Entry(material_id, {"model": "x"})
    entry.brdf = Held(n)
    cache.hold(entry)
    return entry


def test_exported_tables_are_bounded_and_evict_when_added():
    cache = MemoryCache(budget_bytes=10_000)
    other = held_entry(cache, "other", 3_000)
    entry = held_entry(cache, "e", 1_000)
    for k in range(cache_module.TABLES_PER_ENTRY + 3):
        assert cache.keep_table(entry, ("exr", k), bytes(1_000), entry.brdf)
        assert len(entry.tables) <= cache_module.TABLES_PER_ENTRY
        assert cache.nbytes() <= cache.budget_bytes
    assert list(entry.tables) == [("exr", k) for k in range(3, 3 + cache_module.TABLES_PER_ENTRY)]
    assert cache.table(entry, ("exr", 3)) is not None and list(entry.tables)[-1] == ("exr", 3)
    # a larger file: the other material goes first, then this one's older files
    assert cache.keep_table(entry, ("exr", "big"), bytes(6_500), entry.brdf)
    assert "other" not in cache and other.brdf is None
    assert cache.nbytes() <= cache.budget_bytes and ("exr", "big") in entry.tables
    # a file larger than the budget on its own is not kept; nor one made from another build
    assert not cache.keep_table(entry, ("exr", "huge"), bytes(20_000), entry.brdf)
    assert not cache.keep_table(entry, ("exr", "stale"), bytes(10), Held(1))
    assert cache.nbytes() <= cache.budget_bytes


def test_the_table_route_keeps_its_files_in_the_budget(tmp_path):
    catalog = Catalog([{"id": "white", "spec": {"model": "lambert", "albedo": 0.8}}], budget_bytes=200_000)
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_catalog] = lambda: catalog
    with TestClient(app) as c:
        sizes = []
        for n in range(2, 9):
            r = c.get("/v1/materials/white/table", params={"shape": f"{n},{n},{2 * n}"})
            assert r.status_code == 200
            sizes.append(len(r.content))
            entry = catalog.entry("white")
            assert len(entry.tables) <= cache_module.TABLES_PER_ENTRY
            assert catalog.cache.nbytes() <= catalog.cache.budget_bytes
            assert catalog.cache.nbytes() == estimate_nbytes(entry.brdf) + sum(map(len, entry.tables.values()))
        again = c.get("/v1/materials/white/table", params={"shape": "8,8,16"})
        assert len(again.content) == sizes[-1]


def test_what_a_brdf_builds_lazily_counts_at_its_next_uses():
    """A table's sampling structure, built by its first sample, counts from the next use."""
    catalog = Catalog([{"id": "t", "spec": {"model": "table", "source": BAKE, "shape": [16, 16, 32]}}])
    brdf = catalog.brdf("t")
    entry = catalog.entry("t")
    before = entry.nbytes
    assert before == estimate_nbytes(brdf)
    brdf.sample(np.array([[0.0, 0.0, 1.0]]), np.full((1, 3), 0.5))
    catalog.brdf("t")  # the second use measures again
    assert entry.nbytes == estimate_nbytes(brdf) > before
    assert catalog.cache.nbytes() == entry.nbytes
