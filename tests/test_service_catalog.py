"""The built-in catalog, catalog and scene files, settings and the ``brdf serve`` command."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf import models
from brdf.service import cli
from brdf.service.app import create_app
from brdf.service.catalog import Catalog, CatalogFileError, builtin_entries, parse_entries, read_document
from brdf.service.settings import Settings

MEASURED = ["alum-bronze", "black-obsidian", "blue-acrylic", "chrome", "gold-metallic-paint", "green-latex",
            "nickel", "pearl-paint", "pink-felt", "red-fabric", "two-layer-gold", "white-diffuse-bball"]
BUILTIN = {e["id"]: e for e in builtin_entries()}


def test_builtin_catalog_has_the_promised_materials():
    assert len(BUILTIN) >= 20
    sources = [e["spec"]["source"]["material"] for e in BUILTIN.values()
               if e["spec"]["model"] == "table" and e["spec"].get("source", {}).get("model") == "nbrdf"]
    assert sorted(sources) == sorted(MEASURED)
    by_model = {}
    for e in BUILTIN.values():
        by_model.setdefault(e["spec"]["model"], []).append(e["spec"])
        assert e["description"]
    iors = {s.get("ior") for s in by_model["microfacet"]}
    assert {"Au", "Ag", "Al", "Cr"} <= iors
    assert any(s.get("ior") == "Cu" for s in by_model["cook-torrance"]) and "phong" in by_model
    assert any("alpha_u" in s and s["alpha_u"] != s["alpha_v"] for s in by_model["microfacet"])
    assert {"lambert", "ward", "ashikhmin-shirley", "blinn-torrance-sparrow"} <= set(by_model)


@pytest.mark.parametrize("material_id", sorted(BUILTIN))
def test_every_builtin_entry_builds(material_id):
    spec = BUILTIN[material_id]["spec"]
    if spec["model"] == "table" and "source" in spec:
        spec = spec["source"]  # what is baked (the bake itself: next test)
    brdf = models.from_spec(spec)
    f = brdf.eval([0.3, 0.1, 0.9], [-0.2, 0.4, 0.8])
    assert f.shape == (1, brdf.channels) and np.all(np.isfinite(f)) and np.all(f >= 0)


def test_a_measured_entry_bakes_to_a_table():
    spec = {**BUILTIN["merl-white-diffuse-bball"]["spec"], "shape": [4, 4, 8]}  # tiny: cheap to bake
    table = models.from_spec(spec)
    assert table.channels == 3
    f = table.eval([0.3, 0.1, 0.9], [-0.2, 0.4, 0.8])[0]
    assert np.all((f > 0.05) & (f < 0.5))  # a white diffuse ball: about 0.1-0.15 /sr


def test_phong_copper_highlight_is_white_where_cook_torrance_is_copper():
    """The lecture's comparison: Phong's highlight takes the light's colour (plastic),
    Cook-Torrance's takes the metal's (Fresnel of copper: red > green > blue)."""
    theta = np.radians(30.0)
    wo = np.array([np.sin(theta), 0.0, np.cos(theta)])
    mirror = np.array([-wo[0], 0.0, wo[2]])
    off = np.array([np.sin(-1.2), 0.0, np.cos(1.2)])  # 40+ degrees from the mirror direction
    highlight = {}
    for mid in ("copper-cook-torrance", "copper-phong"):
        brdf = models.from_spec(BUILTIN[mid]["spec"])
        highlight[mid] = brdf.eval(mirror, wo)[0] - brdf.eval(off, wo)[0]
    ct, ph = highlight["copper-cook-torrance"], highlight["copper-phong"]
    assert ct[0] > ct[1] > ct[2] and ct[0] / ct[2] > 1.3
    np.testing.assert_allclose(ph / ph[0], 1.0, rtol=0.02)


@pytest.mark.parametrize("material_id", [i for i, e in BUILTIN.items() if e["spec"]["model"] != "table"])
def test_builtin_analytic_materials_keep_energy(material_id):
    brdf = models.from_spec(BUILTIN[material_id]["spec"])
    if not brdf.energy_conserving:
        pytest.skip("model documented as not energy conserving")
    theta = np.radians([0.0, 45.0, 75.0])
    wo = np.stack([np.sin(theta), np.zeros(3), np.cos(theta)], axis=1)
    albedo = brdf.albedo(wo, n=8192, seed=3)
    assert np.all(albedo <= 1.03), albedo


# -- catalog files ---------------------------------------------------------------------------
def test_catalog_file_json_and_toml_extend_and_replace(tmp_path):
    js = tmp_path / "c.json"
    js.write_text(json.dumps({"materials": [
        {"id": "white-lambert", "spec": {"model": "lambert", "albedo": 0.5}, "description": "replaced"},
        {"id": "extra", "spec": {"model": "lambert"}},
    ]}))
    cat = Catalog.from_settings(Settings(catalog=str(js)))
    assert len(cat) == len(BUILTIN) + 1
    assert cat.entry("white-lambert").description == "replaced" and cat.entry("white-lambert").origin == "file"
    toml = tmp_path / "c.toml"
    toml.write_text('[[materials]]\nid = "t"\ndescription = "from toml"\n'
                    '[materials.spec]\nmodel = "lambert"\nalbedo = [0.1, 0.2, 0.3]\n')
    only = Catalog.from_settings(Settings(catalog=str(toml), builtin=False))
    assert [m["id"] for m in only.list()] == ["t"]
    np.testing.assert_allclose(only.brdf("t").eval([0, 0, 1], [0, 0, 1]), [np.array([0.1, 0.2, 0.3]) / np.pi])


@pytest.mark.parametrize("doc, needle", [
    ([{"id": "a b", "spec": {"model": "lambert"}}], "materials[0].id"),
    ([{"id": "a", "spec": {"model": "lambert"}}, {"id": "a", "spec": {"model": "lambert"}}], "duplicate id"),
    ([{"id": "a"}], "materials[0].spec"),
    ([{"id": "a", "spec": {"model": "lambert"}, "colour": 1}], "unknown keys"),
    ({"nothing": []}, "expected a list"),
])
def test_catalog_file_errors_name_file_and_entry(doc, needle):
    with pytest.raises(CatalogFileError) as e:
        parse_entries(doc, "my.json")
    assert "my.json" in str(e.value) and needle in str(e.value)


def test_unreadable_or_invalid_files_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(CatalogFileError, match="bad.json: not valid JSON"):
        read_document(bad)
    with pytest.raises(CatalogFileError, match="missing.toml: cannot read"):
        read_document(tmp_path / "missing.toml")


# -- settings and the command ---------------------------------------------------------------------
def test_settings_come_from_the_environment(monkeypatch):
    monkeypatch.setenv("BRDF_MAX_BATCH", "77")
    monkeypatch.setenv("BRDF_API_TOKEN", "t0k")
    monkeypatch.setenv("BRDF_BUILTIN", "false")
    s = Settings()
    assert (s.max_batch, s.api_token, s.builtin) == (77, "t0k", False)
    assert Settings(**{k.removeprefix("BRDF_").lower(): v for k, v in s.env().items()}) == s


def test_serve_refuses_bad_files_and_settings(tmp_path, capsys):
    bad = tmp_path / "broken.json"
    bad.write_text("[{\"id\": \"x\"}]")
    assert cli.main(["serve", "--catalog", str(bad), "--port", "1"]) == 2
    assert "broken.json" in capsys.readouterr().err
    assert cli.main(["serve", "--scene", str(tmp_path / "nope.json")]) == 2
    assert "nope.json" in capsys.readouterr().err
    assert cli.main(["serve", "--workers", "0"]) == 2
    assert "workers" in capsys.readouterr().err


def test_startup_scene_prepares_only_its_materials(tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"materials": ["white-lambert", "gold"], "needs": ["eval", "sample"]}))
    app = create_app(Settings(scene=str(scene)))
    with TestClient(app) as c:
        assert app.state.ready.wait(60)
        assert c.get("/readyz").json()["status"] == "ready"
        loaded = {m["id"] for m in c.get("/v1/materials").json() if m["loaded"]}
        assert loaded == {"white-lambert", "gold"}
        report = app.state.scene_report
        assert [m["id"] for m in report["materials"]] == ["white-lambert", "gold"]


def test_a_failed_startup_scene_is_reported_without_server_paths(tmp_path):
    """A scene whose table file is missing: /readyz is 503 and says which material failed and
    why, naming the file but not its server folder (issue 18: no server path in an answer)."""
    table = tmp_path / "private-folder" / "broken.binary"
    table.parent.mkdir()
    # no file: the table factory names the path it did not find
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps([{"id": "broken", "spec": {"model": "table", "path": str(table)}}]))
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"materials": ["broken"]}))
    app = create_app(Settings(catalog=str(catalog), scene=str(scene)))
    with TestClient(app) as c:
        for _ in range(600):
            r = c.get("/readyz")
            if r.status_code == 503 and r.json()["status"] == "failed":
                break
            time.sleep(0.1)
        assert r.status_code == 503 and r.json()["status"] == "failed", r.text
        assert "private-folder" not in r.text and str(tmp_path) not in r.text, r.text
        assert "'broken'" in r.json()["detail"] and "broken.binary" in r.json()["detail"], r.text


def test_scene_file_naming_unknown_material_fails_at_start(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text('materials = ["white-lambert", "no-such"]\n')
    with pytest.raises(CatalogFileError, match="no-such"):
        create_app(Settings(scene=str(scene)))
