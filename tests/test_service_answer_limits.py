"""Every answer is bounded before any work: rows x columns x 4 bytes within
``BRDF_MAX_ANSWER_MB`` (the columns from the material's channels C: eval C, pdf 1,
eval_pdf C + 1, sample 3 + 1 + C, as the binary format describes them) and JSON rows within
``BRDF_MAX_JSON_ROWS``; beyond either, 413 with a JSON detail naming the setting.

The expected verdicts are computed here from those rules, on a 3-channel and an 8-channel
material, one row each side of the boundary; the work behind an answer is watched to show
that a refused query never reaches it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf.service import compute, query
from brdf.service.app import create_app
from brdf.service.catalog import Catalog
from brdf.service.deps import get_catalog, get_settings
from brdf.service.settings import Settings

OCTET = {"Content-Type": "application/octet-stream"}
WAVELENGTHS = [400.0, 440.0, 480.0, 520.0, 560.0, 600.0, 640.0, 680.0]
CHANNELS = {"white": 3, "spectral": 8}
#: the answer's float32 columns per operation, from the binary format's description
COLUMNS = {"eval": lambda c: c, "pdf": lambda c: 1, "eval_pdf": lambda c: c + 1, "sample": lambda c: 4 + c}
MAX_ANSWER_BYTES = 480  # 40 rows of eval_pdf on the RGB material, 13 of sample on it
MAX_JSON_ROWS = 16


def catalog() -> Catalog:
    return Catalog([
        {"id": "white", "spec": {"model": "lambert", "albedo": 0.8}},
        {"id": "spectral", "spec": {"model": "lambert", "albedo": 0.5, "wavelengths": WAVELENGTHS}},
    ])


def app_with(settings: Settings):
    app = create_app(Settings(builtin=False))
    cat = catalog()
    app.dependency_overrides[get_settings] = lambda: settings
    app.dependency_overrides[get_catalog] = lambda: cat
    app.state.catalog = cat
    return app


@pytest.fixture(scope="module")
def client():
    settings = Settings(builtin=False, max_batch=10_000, max_answer_mb=MAX_ANSWER_BYTES / 2**20,
                        max_json_rows=MAX_JSON_ROWS)
    with TestClient(app_with(settings)) as c:
        yield c


class Watched:
    """A BRDF that records every call of its interface (channels pass through)."""

    def __init__(self, brdf, calls: list):
        self.brdf, self.calls, self.channels = brdf, calls, brdf.channels

    def __getattr__(self, name):
        real = getattr(self.brdf, name)
        if name not in ("eval", "pdf", "eval_pdf", "sample"):
            return real

        def call(*a, **kw):
            self.calls.append(name)
            return real(*a, **kw)

        return call


@pytest.fixture
def work_calls(client, monkeypatch):
    """The calls that reached the work behind an answer: the BRDF interface, and the
    uniforms a seeded sample draws."""
    calls = []
    cat = client.app.state.catalog
    real_brdf, real_uniforms = cat.brdf, compute.uniforms
    monkeypatch.setattr(cat, "brdf", lambda material_id: Watched(real_brdf(material_id), calls))

    def uniforms(*a, **kw):
        calls.append("uniforms")
        return real_uniforms(*a, **kw)

    monkeypatch.setattr(compute, "uniforms", uniforms)
    return calls


def body(op: str, n: int) -> bytes:
    """n binary rows for op: unit directions above the horizon (and uniforms for sample)."""
    rng = np.random.default_rng(n)
    w = rng.normal(size=(n, 3))
    w[:, 2] = np.abs(w[:, 2]) + 0.1
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    other = rng.random((n, 3)) if op == "sample" else w[::-1]
    return np.concatenate([w, other], axis=1).astype("<f4").tobytes()


def assert_413(r, setting: str):
    assert r.status_code == 413, r.text
    assert r.headers["content-type"].startswith("application/json")
    detail = r.json()["detail"]
    assert isinstance(detail, str) and setting in detail, detail


@pytest.mark.parametrize("material", sorted(CHANNELS))
@pytest.mark.parametrize("op", sorted(COLUMNS))
def test_binary_answer_bytes_are_bounded_by_the_material_s_channels(client, work_calls, op, material):
    width = COLUMNS[op](CHANNELS[material])
    most = MAX_ANSWER_BYTES // (width * 4)
    assert most >= 1
    url = f"/v1/materials/{material}/{op}"
    r = client.post(url, content=body(op, most), headers=OCTET)
    assert r.status_code == 200, r.text
    assert len(r.content) == most * width * 4 and r.headers["x-count"] == str(most)
    assert r.headers["x-channels"] == str(1 if op == "pdf" else CHANNELS[material])
    work_calls.clear()
    r = client.post(url, content=body(op, most + 1), headers=OCTET)
    assert_413(r, "BRDF_MAX_ANSWER_MB")
    assert str(most + 1) in r.json()["detail"] and work_calls == []


@pytest.mark.parametrize("op", ["eval", "pdf", "eval_pdf"])
def test_json_pairs_are_capped_in_rows(client, work_calls, op):
    ok = {"wi": [[0.0, 0.0, 1.0]] * MAX_JSON_ROWS, "wo": [[0.0, 0.6, 0.8]]}  # one wo row broadcasts
    r = client.post(f"/v1/materials/white/{op}", json=ok)
    assert r.status_code == 200, r.text
    assert len(r.json()["pdf" if op == "pdf" else "value"]) == MAX_JSON_ROWS
    work_calls.clear()
    over = {"wi": [[0.0, 0.0, 1.0]], "wo": [[0.0, 0.6, 0.8]] * (MAX_JSON_ROWS + 1)}
    r = client.post(f"/v1/materials/white/{op}", json=over)
    assert_413(r, "BRDF_MAX_JSON_ROWS")
    assert work_calls == []


def test_json_sample_count_is_capped_before_drawing(client, work_calls):
    seeded = {"wo": [[0.0, 0.0, 1.0]], "seed": 7, "count": MAX_JSON_ROWS}
    r = client.post("/v1/materials/white/sample", json=seeded)
    assert r.status_code == 200 and len(r.json()["pdf"]) == MAX_JSON_ROWS
    work_calls.clear()
    r = client.post("/v1/materials/white/sample", json={**seeded, "count": MAX_JSON_ROWS + 1})
    assert_413(r, "BRDF_MAX_JSON_ROWS")
    assert work_calls == []  # no uniforms were drawn
    r = client.post("/v1/materials/white/sample",
                    json={"wo": [[0.0, 0.0, 1.0]] * (MAX_JSON_ROWS + 1), "u": [[0.5, 0.5, 0.5]]})
    assert_413(r, "BRDF_MAX_JSON_ROWS")


def test_json_answer_bytes_are_bounded_too(client):
    # 8 channels: sample answers 12 columns, 48 bytes a row: 10 rows fit in 480 bytes, 11 do not
    seeded = {"wo": [[0.0, 0.0, 1.0]], "seed": 1}
    assert client.post("/v1/materials/spectral/sample", json={**seeded, "count": 10}).status_code == 200
    assert_413(client.post("/v1/materials/spectral/sample", json={**seeded, "count": 11}), "BRDF_MAX_ANSWER_MB")


def test_json_body_rows_are_counted_before_parsing(client, monkeypatch):
    parsed = []
    real = query.PairsRequest.model_validate_json

    def watched(data, *a, **kw):
        parsed.append(len(data))
        return real(data, *a, **kw)

    monkeypatch.setattr(query.PairsRequest, "model_validate_json", watched)
    rows = ",".join(["[0,0,1]"] * (2 * MAX_JSON_ROWS + 2))
    text = f'{{"wi":[{rows}],"wo":[[0,0,1]]}}'
    r = client.post("/v1/materials/white/eval", content=text, headers={"Content-Type": "application/json"})
    assert_413(r, "BRDF_MAX_JSON_ROWS")
    assert parsed == []


def test_default_limits_refuse_a_tiny_request_for_millions_of_rows():
    settings = Settings(builtin=False)
    assert settings.max_json_rows == 65_536 and settings.max_answer_mb == 256
    with TestClient(app_with(settings)) as c:
        small = json.dumps({"wo": [[0, 0, 1]], "seed": 1, "count": 10_000_000})
        assert len(small) < 60
        r = c.post("/v1/materials/white/sample", content=small, headers={"Content-Type": "application/json"})
        assert_413(r, "BRDF_MAX_JSON_ROWS")
        r = c.post("/v1/materials/white/sample", json={"wo": [[0, 0, 1]], "seed": 1, "count": 65_536})
        assert r.status_code == 200 and len(r.json()["pdf"]) == 65_536


def test_limits_follow_the_settings():
    limits = query.Limits.of(Settings(max_batch=5, max_answer_mb=2, max_json_rows=9))
    assert limits == query.Limits(5, 2 * 2**20, 9)
    assert [query.columns(op, 5) for op in ("eval", "pdf", "eval_pdf", "sample")] == [5, 1, 6, 9]


# -- table files: values of the file within BRDF_MAX_ANSWER_MB, before any baking -----------

#: exactly a 4 x 4 x 8 OpenEXR table of 3 float32 channels
TABLE_LIMIT = 4 * 4 * 8 * 3 * 4


@pytest.fixture(scope="module")
def table_client():
    settings = Settings(builtin=False, max_answer_mb=TABLE_LIMIT / 2**20)
    with TestClient(app_with(settings)) as c:
        yield c


@pytest.mark.parametrize("material, fmt, shape", [
    ("white", "exr", "4,4,8"),      # 3 channels x 4 bytes: the limit itself
    ("white", "exr", "4,4,9"),      # one more column of cells
    ("spectral", "exr", "4,4,8"),   # 8 channels
    ("white", "merl", "4,4,8"),     # MERL: three float64 channels
    ("white", "merl", None),        # MERL's only shape, 90 x 90 x 180
    ("white", "exr", None),         # the default 90 x 90 x 180
])
def test_a_table_file_over_the_answer_limit_is_413_before_baking(table_client, material, fmt, shape,
                                                                   monkeypatch):
    cells = int(np.prod([int(x) for x in shape.split(",")])) if shape else 90 * 90 * 180
    size = cells * (3 * 8 if fmt == "merl" else CHANNELS[material] * 4)
    baked = []
    real = compute.export_table
    monkeypatch.setattr(compute, "export_table", lambda *a: baked.append(a) or real(*a))
    params = {"format": fmt, **({"shape": shape} if shape else {})}
    r = table_client.get(f"/v1/materials/{material}/table", params=params)
    if size <= TABLE_LIMIT:
        assert r.status_code == 200, r.text
        assert len(r.content) > 0 and baked
    else:
        assert r.status_code == 413, r.text
        assert "BRDF_MAX_ANSWER_MB" in r.json()["detail"]
        assert not baked
