"""The store shared by workers: generations (a material deleted and re-created under one id
is the new one for every worker), whole records or none, private folders, recovery after a
writer was killed at each step of a create or delete, and the id and description checks.

Answers are checked against the closed form of a Lambertian, f = albedo / pi.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from fastapi.testclient import TestClient

from brdf.service.app import create_app
from brdf.service.catalog import (DESCRIPTION_MAX_LENGTH, Catalog, MaterialExists, MaterialNotFound, SharedStore,
                                  check_id)
from brdf.service.settings import Settings

pytestmark = pytest.mark.timeout(300)
TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
UP = ([0, 0, 1], [0, 0, 1])


def lambert(albedo: float) -> dict:
    return {"model": "lambert", "albedo": albedo}


def f_normal(catalog: Catalog, material_id: str) -> float:
    value = catalog.brdf(material_id).eval(*UP)
    return float(np.asarray(value)[0, 0])


def two_workers(folder):
    """Two catalogs on one store folder, as two worker processes have."""
    return [Catalog([{"id": "white", "spec": lambert(0.5)}], store=folder) for _ in range(2)]


# -- generations --------------------------------------------------------------------------
def test_a_worker_holding_the_old_material_answers_with_the_recreated_one(tmp_path):
    a, b = two_workers(tmp_path)
    a.add("x", lambert(0.2))
    assert f_normal(b, "x") == pytest.approx(0.2 / np.pi, rel=1e-6)  # b builds and holds the old one
    old = b.entry("x")
    assert old.brdf is not None and "x" in b.cache
    a.remove("x")
    a.add("x", lambert(0.8))
    assert f_normal(b, "x") == pytest.approx(0.8 / np.pi, rel=1e-6)
    new = b.entry("x")
    assert new is not old and new.generation == a.entry("x").generation != old.generation
    assert old.brdf is None  # the old material was unloaded, not kept beside the new one
    assert b.cache.ids() == ["x"] and b.cache._held["x"] is new
    listed = {m["id"]: m for m in b.list()}
    assert set(listed) == {"white", "x"}


def test_a_worker_lists_without_what_another_deleted(tmp_path):
    a, b = two_workers(tmp_path)
    a.add("x", lambert(0.2))
    a.brdf("x")
    b.remove("x")
    assert [m["id"] for m in a.list()] == ["white"]
    assert "x" not in a.cache


def test_recreated_in_a_worker_that_never_saw_the_delete(tmp_path):
    """b's lookups between the delete and the re-create see nothing; its list afterwards
    shows the new material, and its delete removes exactly the new one."""
    a, b = two_workers(tmp_path)
    a.add("x", lambert(0.2))
    b.brdf("x")
    a.remove("x")
    a.add("x", lambert(0.8))
    assert {m["id"] for m in b.list()} == {"white", "x"}
    assert f_normal(b, "x") == pytest.approx(0.8 / np.pi, rel=1e-6)
    b.remove("x")
    assert "x" not in a and "x" not in b
    with pytest.raises(MaterialNotFound):
        a.remove("x")


def test_a_delete_of_an_older_generation_leaves_the_new_one(tmp_path):
    a, b = two_workers(tmp_path)
    a.add("x", lambert(0.2))
    old = b.entry("x").generation
    a.remove("x")
    a.add("x", lambert(0.8))
    with pytest.raises(MaterialNotFound):
        SharedStore(tmp_path).delete("x", generation=old)
    assert f_normal(b, "x") == pytest.approx(0.8 / np.pi, rel=1e-6)


def test_two_workers_creating_one_id_one_wins(tmp_path):
    a, b = two_workers(tmp_path)
    b.entry("white")
    a.add("x", lambert(0.2))
    with pytest.raises(MaterialExists):
        b.add("x", lambert(0.8))
    assert f_normal(b, "x") == pytest.approx(0.2 / np.pi, rel=1e-6)
    with pytest.raises(MaterialExists):  # catalog materials are not shadowed by the store
        a.add("white", lambert(0.8))


# -- records and folders ----------------------------------------------------------------------
def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_records_are_whole_private_files_and_folders_are_private(tmp_path):
    store = tmp_path / "data" / "materials"
    catalog = Catalog(store=store)
    catalog.add("x", lambert(0.2), "a description")
    records = list(store.glob("*.json"))
    assert len(records) == 1 and _mode(records[0]) == 0o600 and _mode(store) == 0o700
    rec = json.loads(records[0].read_text())
    assert rec["id"] == "x" and rec["spec"] == lambert(0.2) and len(rec["generation"]) == 32
    assert not [p for p in store.iterdir() if p.name.endswith(".tmp")]


def test_data_dir_folders_are_private(tmp_path):
    configured = tmp_path / "new" / "data"
    app = create_app(Settings(builtin=False, data_dir=str(configured)))
    root = app.state.data_dir()
    assert root == configured and _mode(configured) == 0o700 and _mode(configured / "files") == 0o700
    scratch_app = create_app(Settings(builtin=False))
    scratch = scratch_app.state.data_dir()
    try:
        assert _mode(scratch) == 0o700 and _mode(scratch / "files") == 0o700
    finally:
        scratch_app.state.data_dir.remove_scratch()
    assert not scratch.exists()


def test_a_wider_files_folder_is_narrowed(tmp_path):
    (tmp_path / "files").mkdir(mode=0o755)
    os.chmod(tmp_path / "files", 0o755)
    create_app(Settings(builtin=False, data_dir=str(tmp_path))).state.data_dir()
    assert _mode(tmp_path / "files") == 0o700


# -- recovery ---------------------------------------------------------------------------------
def _plant(tmp_path):
    """A data folder as a killed worker may leave it: a half temporary record, an upload no
    record names, a record whose file is missing, beside a whole material with its file."""
    store, uploads = tmp_path / "materials", tmp_path / "files"
    uploads.mkdir()
    catalog = Catalog(store=store)
    catalog.add("whole", lambert(0.3))
    kept = uploads / "kept.exr"
    kept.write_bytes(b"x")
    catalog.add("with-file", lambert(0.4), origin="upload", files=(kept,))
    lost = uploads / "lost.exr"
    lost.write_bytes(b"x")
    catalog.add("file-lost", lambert(0.6), origin="upload", files=(lost,))
    lost.unlink()
    (store / ".0123abcd.tmp").write_text('{"id": "half", "spec": {"mod')
    (uploads / "orphan.binary").write_bytes(b"\0" * 64)
    return store, uploads


def test_first_process_sweeps_what_a_killed_writer_left(tmp_path):
    store, uploads = _plant(tmp_path)
    first = SharedStore(store)
    assert first.attach(uploads) is True
    try:
        assert sorted(p.name for p in uploads.iterdir()) == ["kept.exr"]
        assert not list(store.glob("*.tmp")) and not list(store.glob(".*.tmp"))
        catalog = Catalog(store=store)
        assert {m["id"] for m in catalog.list()} == {"whole", "with-file"}  # file-lost is ignored
        assert f_normal(catalog, "with-file") == pytest.approx(0.4 / np.pi, rel=1e-6)
        assert "file-lost" not in catalog and "half" not in catalog
        catalog.add("file-lost", lambert(0.7))  # an ignored record does not hold its id
        assert f_normal(catalog, "file-lost") == pytest.approx(0.7 / np.pi, rel=1e-6)
    finally:
        first.detach()


def test_a_process_starting_beside_a_serving_one_does_not_sweep(tmp_path):
    store, uploads = tmp_path / "materials", tmp_path / "files"
    uploads.mkdir()
    serving = SharedStore(store)
    assert serving.attach(uploads) is True
    try:
        in_progress = uploads / "being-written.exr"  # a sibling's upload, its record not yet written
        in_progress.write_bytes(b"x")
        restarted = SharedStore(store)
        assert restarted.attach(uploads) is False
        restarted.detach()
        assert in_progress.exists()
    finally:
        serving.detach()
    again = SharedStore(store)
    assert again.attach(uploads) is True  # the next server start, alone: it sweeps
    again.detach()
    assert not in_progress.exists()


CRASH = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from brdf.service.catalog import Catalog, store

    point, folder = sys.argv[1], Path(sys.argv[2])
    catalog = Catalog(store=folder / "materials")
    uploads = folder / "files"
    uploads.mkdir(exist_ok=True)
    catalog.add("before", {"model": "lambert", "albedo": 0.1})
    upload = uploads / "up.exr"
    upload.write_bytes(b"not read")
    if point == "delete":
        catalog.add("gone", {"model": "lambert", "albedo": 0.2}, origin="upload", files=(upload,))
    def die(*args, **kw):
        os.kill(os.getpid(), signal.SIGKILL)
    real_link = os.link
    def link_then_die(*args):
        real_link(*args)
        die()
    if point == "before-link":     # the temporary record is complete, not yet linked
        store.os.link = die
    elif point == "after-link":    # linked: the material exists; its temporary name not yet removed
        store.os.link = link_then_die
    elif point == "upload":        # the upload's file is written, its record not begun
        store._fsync_file = die
    elif point == "delete":        # the record is removed, the file not yet
        store.fsync_folder = die
        catalog.remove("gone")
    catalog.add("x", {"model": "lambert", "albedo": 0.5}, origin="upload", files=(upload,))
    print("not killed")
""")


@pytest.mark.parametrize("point, present", [("before-link", False), ("after-link", True), ("upload", False),
                                            ("delete", False)])
def test_a_writer_killed_at_each_step_leaves_a_store_the_next_start_can_use(tmp_path, point, present):
    """A writer is SIGKILLed at each step of a create or delete; the next start sees either
    the whole material or none, no temporary record and no file no record names."""
    run = subprocess.run([sys.executable, "-c", CRASH, point, str(tmp_path)], capture_output=True, timeout=120)
    assert run.returncode == -9, run.stderr.decode()[-2000:]
    store, uploads = tmp_path / "materials", tmp_path / "files"
    left_before = [p.name for p in store.iterdir() if p.name.endswith(".tmp")] + os.listdir(uploads)
    assert left_before, "the crash left nothing to recover: the test would not test recovery"
    start = SharedStore(store)
    assert start.attach(uploads)
    try:
        catalog = Catalog(store=store)
        expected = {"before"} | ({"x"} if present else set())
        assert {m["id"] for m in catalog.list()} == expected
        assert f_normal(catalog, "before") == pytest.approx(0.1 / np.pi, rel=1e-6)
        if present:
            assert f_normal(catalog, "x") == pytest.approx(0.5 / np.pi, rel=1e-6)
        assert not [p for p in store.iterdir() if p.name.endswith(".tmp")]
        named = {str(f) for e in start.entries() for f in e.files}
        assert {str(p) for p in uploads.iterdir()} == named
        for record in store.glob("*.json"):
            json.loads(record.read_text())  # whole
        if not present:
            catalog.add("x", lambert(0.9))  # the id is free again
            assert f_normal(catalog, "x") == pytest.approx(0.9 / np.pi, rel=1e-6)
    finally:
        start.detach()


# -- ids and descriptions -----------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["", ".", "..", "...", "abc\n", "a\nb", "a/b", "x" * 65, "é", None, 3])
def test_check_id_refuses_the_whole_string(bad):
    with pytest.raises(ValueError, match="id:"):
        check_id(bad)


@pytest.mark.parametrize("good", ["a", "a.b", ".a", "..a", "-", "_", "x" * 64, "A-z_0.9"])
def test_check_id_accepts(good):
    assert check_id(good) == good


@pytest.fixture
def client(tmp_path):
    app = create_app(Settings(builtin=False, api_token=TOKEN, data_dir=str(tmp_path)))
    with TestClient(app) as c:
        yield c


@pytest.mark.parametrize("bad", [".", "..", "...", "abc\n", "x" * 65])
def test_json_and_multipart_refuse_the_same_ids(client, bad):
    r = client.post("/v1/materials", json={"id": bad, "spec": lambert(0.5)}, headers=AUTH)
    assert r.status_code == 422 and "detail" in r.json()
    exr = _exr(client)
    r = client.post("/v1/materials", data={"id": bad}, files={"file": ("t.exr", exr)}, headers=AUTH)
    assert r.status_code == 422 and "detail" in r.json()
    assert [m["id"] for m in client.get("/v1/materials").json()] == ["src"]


@pytest.mark.parametrize("path", ["...", "abc%0A", "x" * 65])
def test_path_ids_are_checked_whole(client, path):
    for method in ("GET", "DELETE"):
        r = client.request(method, f"/v1/materials/{path}", headers=AUTH)
        assert r.status_code == 422 and "detail" in r.json()


def _exr(client) -> bytes:
    if "src" not in {m["id"] for m in client.get("/v1/materials").json()}:
        assert client.post("/v1/materials", json={"id": "src", "spec": lambert(0.5)}, headers=AUTH).status_code == 201
    r = client.get("/v1/materials/src/table", params={"format": "exr", "shape": "4,4,8"})
    assert r.status_code == 200
    return r.content


def test_description_limit_is_the_same_for_json_and_multipart(client):
    exr = _exr(client)
    longest, over = "d" * DESCRIPTION_MAX_LENGTH, "d" * (DESCRIPTION_MAX_LENGTH + 1)
    r = client.post("/v1/materials", json={"id": "j-over", "spec": lambert(0.5), "description": over}, headers=AUTH)
    assert r.status_code == 422
    r = client.post("/v1/materials", data={"id": "m-over", "description": over}, files={"file": ("t.exr", exr)},
                    headers=AUTH)
    assert r.status_code == 422 and "description" in r.json()["detail"]
    r = client.post("/v1/materials", json={"id": "j", "spec": lambert(0.5), "description": longest}, headers=AUTH)
    assert r.status_code == 201
    r = client.post("/v1/materials", data={"id": "m", "description": longest}, files={"file": ("t.exr", exr)},
                    headers=AUTH)
    assert r.status_code == 201, r.text
    listed = {m["id"]: m["description"] for m in client.get("/v1/materials").json()}
    assert listed == {"src": "", "j": longest, "m": longest}
