"""Anisotropic materials and RGL files over HTTP: a 4D table or a ``.bsdf`` from ``GET
/v1/materials/{id}/table``, and ``.bsdf`` uploads. Each answer is read back with the
package's own readers and compared with the material's exact model (independent of the
route that made it)."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf import models
from brdf.service.app import create_app
from brdf.service.settings import Settings
from brdf.tabulate import metrics

TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
WARD = {"model": "ward", "rho_d": 0.05, "rho_s": 0.4, "alpha_x": 0.05, "alpha_y": 0.25}
GGX = {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.2, "alpha_v": 0.4, "ior": "Al"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    with TestClient(create_app(Settings(builtin=False, api_token=TOKEN, data_dir=str(data)))) as c:
        for mid, spec in (("ward", WARD), ("ggx", GGX), ("iso", {"model": "lambert", "albedo": 0.5})):
            r = c.post("/v1/materials", json={"id": mid, "spec": spec}, headers=AUTH)
            assert r.status_code == 201, r.text
        yield c


def _pairs(n=4000, seed=3):
    wi, wo = metrics.random_pairs(n, seed=seed)
    keep = (wi[:, 2] > 0.2) & (wo[:, 2] > 0.2)
    return wi[keep], wo[keep]


def test_an_anisotropic_material_leaves_as_a_4d_table(client, tmp_path):
    r = client.get("/v1/materials/ggx/table", params={"shape": "45,12,24,24"})
    assert r.status_code == 200, r.text
    path = tmp_path / "ggx.exr"
    path.write_bytes(r.content)
    table = models.from_spec({"model": "table", "path": str(path)})
    assert tuple(table.shape) == (45, 12, 24, 24) and not table.isotropic
    exact = models.from_spec(GGX)
    e = metrics.projected_rmse(table, exact, n=1 << 16, seed=5)
    assert e < 0.05, e  # a 3D table of the phi_h = 0 slice would miss by tens of percent
    default = client.get("/v1/materials/ward/table")  # no shape: the default 4D shape
    assert default.status_code == 200
    (tmp_path / "ward.exr").write_bytes(default.content)
    from brdf.tabulate.tables.table4d import DEFAULT_SHAPE

    assert tuple(models.from_spec({"model": "table", "path": str(tmp_path / "ward.exr")}).shape) == tuple(DEFAULT_SHAPE)


def test_rgl_export_reads_back_as_its_source(client, tmp_path):
    r = client.get("/v1/materials/ggx/table", params={"format": "rgl"})
    assert r.status_code == 200 and r.content[:12] == b"tensor_file\0"
    assert r.headers["content-disposition"].endswith('ggx.bsdf"')
    path = tmp_path / "ggx.bsdf"
    path.write_bytes(r.content)
    rgl = models.from_spec({"model": "rgl", "path": str(path)})
    wi, wo = _pairs()
    f, g = rgl.eval(wi, wo)[:, 1], models.from_spec(GGX).eval(wi, wo)[:, 1]
    rel = np.abs(f - g) / g
    assert np.median(rel) < 0.02, np.median(rel)  # docs/rgl-format.md: 0.5 % for this kind


@pytest.mark.parametrize("params, needle", [
    ({"format": "rgl", "shape": "8,8,16"}, "not with format=rgl"),
    ({"format": "merl"}, "anisotropic"),
    ({"shape": "4,4,4,4,4"}, "shape"),
])
def test_bad_table_requests_are_422(client, params, needle):
    r = client.get("/v1/materials/ward/table", params=params)
    assert r.status_code == 422 and needle in r.json()["detail"], r.text


def test_an_isotropic_material_still_leaves_as_a_3d_table(client, tmp_path):
    r = client.get("/v1/materials/iso/table", params={"shape": "8,8,16"})
    assert r.status_code == 200
    (tmp_path / "iso.exr").write_bytes(r.content)
    assert tuple(models.from_spec({"model": "table", "path": str(tmp_path / "iso.exr")}).shape) == (8, 8, 16)


def test_a_bsdf_upload_becomes_an_rgl_material(client, tmp_path):
    from brdf.tabulate.rgl import write

    path = tmp_path / "up.bsdf"
    write.write(models.from_spec(GGX), str(path))
    r = client.post("/v1/materials", data={"id": "uploaded"}, files={"file": ("up.bsdf", path.read_bytes())},
                    headers=AUTH)
    assert r.status_code == 201, r.text
    spec = client.get("/v1/materials/uploaded").json()["spec"]
    assert spec["model"] == "rgl" and spec["file"]["format"] == "rgl"
    wi, wo = _pairs(200)
    served = np.array(client.post("/v1/materials/uploaded/eval",
                                  json={"wi": wi.tolist(), "wo": wo.tolist()}).json()["value"])
    local = models.from_spec({"model": "rgl", "path": str(path)}).eval(wi, wo)
    np.testing.assert_allclose(served, local, rtol=1e-5, atol=1e-7)  # float32 on the wire


def test_a_truncated_bsdf_upload_is_422_naming_the_file_not_a_path(client, tmp_path):
    from brdf.tabulate.rgl import write

    path = tmp_path / "cut.bsdf"
    write.write(models.from_spec(GGX), str(path))
    data = path.read_bytes()[:5000]
    r = client.post("/v1/materials", data={"id": "cut"}, files={"file": ("cut.bsdf", data)}, headers=AUTH)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert "cut.bsdf" in detail and "/" not in detail.split("cut.bsdf")[0][-40:], detail
