"""Hostile material files: EXR headers that ask for more than they hold, ONNX graphs with
control flow, custom domains, external data or oversized weights, and malformed MERL
files, each refused with a message naming the upload (never a server path) before
anything is decoded or run; the files this project writes accepted.

Hostile EXR files are written byte by byte here from the OpenEXR file layout, and the
OpenEXR binding's own header reader confirms what they declare."""

from __future__ import annotations

import gc
import json
import struct
import weakref
import zlib

import numpy as np
import OpenEXR
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from brdf import models, tabulate
from brdf.tabulate import checks, limits
from brdf.tabulate import specs as tabulate_specs
from brdf.tabulate.neural import nbrdf, onnx_export, validate
from brdf.tabulate.tables import exr, merl
from brdf.tabulate.tables import table as table_module
from brdf.tabulate.tables.table import HalfAngleTable

from hostile import loop_body

# -- EXR ---------------------------------------------------------------------------------


def _attr(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def _exr_header(width, height, channels, compression=3) -> bytes:
    """The header of a single-part scanline EXR of FLOAT ``channels`` (up to its offset table)."""
    chlist = b"".join(c.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for c in channels) + b"\0"
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    header = (b"\x76\x2f\x31\x01" + struct.pack("<I", 2)
              + _attr("channels", "chlist", chlist) + _attr("compression", "compression", bytes([compression]))
              + _attr("dataWindow", "box2i", box) + _attr("displayWindow", "box2i", box)
              + _attr("lineOrder", "lineOrder", b"\0") + _attr("pixelAspectRatio", "float", struct.pack("<f", 1))
              + _attr("screenWindowCenter", "v2f", struct.pack("<2f", 0, 0))
              + _attr("screenWindowWidth", "float", struct.pack("<f", 1)) + b"\0")
    return header


def _exr_bytes(width, height, channels, chunk: bytes, shared_chunk=True, compression=3) -> bytes:
    """That header, the offset table and chunks (16 scanlines each for ZIP), which all
    point at the one ``chunk`` when ``shared_chunk``: the file stays small whatever it
    declares."""
    header = _exr_header(width, height, channels, compression)
    lines = (1, 1, 1, 16)[compression]
    n = -(-height // lines)
    body_at = len(header) + 8 * n
    block = struct.pack("<ii", 0, len(chunk)) + chunk
    offsets = [body_at] * n if shared_chunk else [body_at + k * len(block) for k in range(n)]
    body = block if shared_chunk else block * n
    return header + struct.pack(f"<{n}Q", *offsets) + body


def _binding_header(path):
    h = OpenEXR.File(str(path), header_only=True).header()
    (x0, y0), (x1, y1) = (np.asarray(a).tolist() for a in h["dataWindow"])
    return x1 - x0 + 1, y1 - y0 + 1, len(h["channels"])


def _no_decode(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("pixels decoded")

    monkeypatch.setattr(exr, "_decode", refuse)


def test_many_channels_refused_before_decoding(tmp_path, monkeypatch):
    """A 92 KiB EXR with 1024 channels (written by the OpenEXR binding)."""
    path = tmp_path / "wide.exr"
    rng = np.random.default_rng(0)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "brdfFormat": exr.FORMAT,
              "brdfShape": np.array([1, 4, 5], np.int32), "brdfThetaHalf": "sqrt",
              "brdfChannels": ",".join(f"c{i}" for i in range(1024))}
    OpenEXR.File(header, {f"c{i}": rng.random((4, 5)).astype(np.float32) for i in range(1024)}).write(str(path))
    assert 60 * 1024 < path.stat().st_size < 120 * 1024
    assert _binding_header(path) == (5, 4, 1024)
    _no_decode(monkeypatch)
    with pytest.raises(limits.LimitExceeded, match=r"^wide\.exr: 1024 channels, at most 64") as e:
        exr.read(path, name="wide.exr")
    assert str(tmp_path) not in str(e.value)
    exr.check_file(path, "wide.exr", max_channels=1024)  # the count is the only objection


def test_zip_bomb_refused_before_decoding(tmp_path, monkeypatch):
    """A 25 KiB ZIP EXR declaring 2048 x 3413 x 3 FLOAT (80 MiB): every chunk is the same
    16 compressed scanlines of zeros (padded: the file is long enough for its offset table)."""
    width, height = 2048, 3413
    chunk = zlib.compress(bytes(16 * width * 12), 9)
    data = _exr_bytes(width, height, ["B", "G", "R"], chunk.ljust(23 * 1024, b"\0"))
    path = tmp_path / "bomb.exr"
    path.write_bytes(data)
    assert 24 * 1024 < len(data) < 26 * 1024
    assert _binding_header(path) == (width, height, 3)
    decoded = width * height * 3 * 4
    assert 79 * limits.MIB < decoded < 81 * limits.MIB
    layout = exr.parse_layout(data, len(data), "bomb.exr")
    assert layout.decoded_bytes == decoded
    _no_decode(monkeypatch)
    with pytest.raises(limits.LimitExceeded, match=r"^bomb\.exr: decodes to 80\.0 MiB from a .* KiB file"):
        exr.read(path, name="bomb.exr")
    with pytest.raises(limits.LimitExceeded, match=r"bomb\.exr: decodes to 80\.0 MiB, at most 64 MiB"):
        exr.check_file(path, "bomb.exr", max_decoded_bytes=64 * limits.MIB, max_ratio=1e9)


def test_decoded_size_cap_with_honest_chunks(tmp_path):
    """Distinct chunks for every 16 scanlines: the ratio is deflate's, the size cap holds."""
    width, height = 64, 1 << 16
    chunk = zlib.compress(bytes(16 * width * 4), 9)
    data = _exr_bytes(width, height, ["Y"], chunk, shared_chunk=False)
    assert exr.parse_layout(data, len(data), "t.exr").decoded_bytes == 16 * limits.MIB
    path = tmp_path / "t.exr"
    path.write_bytes(data)
    assert _binding_header(path) == (width, height, 1)
    with pytest.raises(limits.LimitExceeded, match="decodes to 16.0 MiB, at most 8 MiB"):
        exr.check_file(path, "t.exr", max_decoded_bytes=8 * limits.MIB)
    assert exr.check_file(path, "t.exr").decoded_bytes == 16 * limits.MIB


def _table_file(tmp_path, shape=(6, 5, 8), channels=3, **kw):
    rng = np.random.default_rng(1)
    t = HalfAngleTable(rng.random(shape + (channels,)), **kw)
    path = tmp_path / f"t{channels}.exr"
    t.save(path)
    return path, t


@pytest.mark.parametrize("channels,kw", [(3, {}), (1, {}), (5, {"wavelengths": [400, 450, 500, 550, 600]})])
def test_tables_this_project_writes_are_accepted(tmp_path, channels, kw):
    path, t = _table_file(tmp_path, channels=channels, **kw)
    layout = exr.check_file(path, "up.exr")
    assert (layout.width, layout.height, len(layout.channels)) == _binding_header(path)
    assert np.array_equal(exr.read(path, name="up.exr").values, t.values.astype(np.float32))


@pytest.mark.parametrize("fill", ["random", "zeros"])
def test_a_full_merl_size_table_is_accepted(tmp_path, fill):
    """90 x 90 x 180 RGB: measured-like noise (ratio ~1) or all zeros (ratio ~480)."""
    values = np.random.default_rng(2).random((90, 90, 180, 3)) if fill == "random" else np.zeros((90, 90, 180, 3))
    path = tmp_path / "full.exr"
    HalfAngleTable(values).save(path)
    layout = exr.check_file(path, "full.exr")
    assert layout.decoded_bytes == 90 * 90 * 180 * 3 * 4
    assert layout.decoded_bytes < limits.EXR_MAX_RATIO * path.stat().st_size


def test_truncated_headers_are_refused(tmp_path):
    path, _ = _table_file(tmp_path)
    data = path.read_bytes()
    end = exr.parse_layout(data, len(data), "t.exr").header_bytes
    cut = tmp_path / "cut.exr"
    for n in (0, 3, 7, 8, 20, end // 2, end - 1, end, end + 8):
        cut.write_bytes(data[:n])
        with pytest.raises(ValueError, match=r"^cut\.exr: (not an OpenEXR|truncated)") as e:
            exr.read(cut, name="cut.exr")
        assert str(tmp_path) not in str(e.value)


@pytest.mark.parametrize("data,match", [
    (b"GIF89a" + bytes(100), "no OpenEXR magic"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 3) + bytes(40), "version 3"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 2 | 0x1000) + bytes(40), "multi-part"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 2 | 0x200) + bytes(40), "tiled"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 2) + b"x" * 200, "attribute name without its terminating"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 2) + b"channels\0chlist\0" + struct.pack("<i", 1 << 30) + bytes(8),
     "attribute 'channels' declares 1073741824 bytes"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 2) + b"channels\0chlist\0" + struct.pack("<i", -5) + bytes(8),
     "declares -5 bytes"),
    (b"\x76\x2f\x31\x01" + struct.pack("<I", 2) + b"\0" + bytes(64), "no 'channels' attribute"),
])
def test_garbage_headers_are_refused(tmp_path, data, match):
    path = tmp_path / "g.exr"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=match) as e:
        exr.read(path, name="upload.exr")
    assert str(e.value).startswith("upload.exr: ") and str(tmp_path) not in str(e.value)


def test_a_huge_window_needs_its_offset_table(tmp_path):
    """2^30 scanlines in a 2 KiB file: the offset table alone would be 512 MiB."""
    data = _exr_header(4, 1 << 30, ["Y"], compression=0).ljust(2048, b"\0")
    with pytest.raises(ValueError, match="truncated file: 1073741824 scanlines"):
        exr.parse_layout(data, len(data), "h.exr")


def test_non_float_and_subsampled_channels_refused(tmp_path, monkeypatch):
    path = tmp_path / "half.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"R": np.zeros((4, 4), np.float16)}).write(str(path))
    _no_decode(monkeypatch)
    with pytest.raises(ValueError, match=r"half\.exr: channel R is HALF, expected FLOAT"):
        exr.read(path, name="half.exr")


# -- MERL --------------------------------------------------------------------------------


@pytest.mark.parametrize("header,body,match", [
    (struct.pack("<3i", 1 << 30, 1 << 30, 1 << 30), b"", "header dimensions"),
    (struct.pack("<3i", 90, 90, 180), b"\0" * 800, "truncated or padded MERL file: 812 bytes"),
    (b"\1\2", b"", "shorter than the 12-byte header"),
])
def test_malformed_merl_refused_naming_the_upload(tmp_path, header, body, match):
    path = tmp_path / "x.binary"
    path.write_bytes(header + body)
    with pytest.raises(merl.MerlFormatError, match=match) as e:
        merl.read(path, name="mine.binary")
    assert str(e.value).startswith("mine.binary: ") and str(tmp_path) not in str(e.value)


def test_merl_source_is_the_upload_name(tmp_path):
    path = tmp_path / "0123abcd.binary"
    HalfAngleTable(np.random.default_rng(3).random((90, 90, 180, 3))).save(path)
    assert merl.read(path, name="gold.binary").source == {"file": "gold.binary"}


# -- ONNX --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fit_model():
    return onnx_export.build_model(nbrdf.load_weights("chrome"), {"source": {"model": "nbrdf", "material": "chrome"}})


def _with(model, nodes=(), inits=(), opsets=(), meta=None):
    m = onnx.ModelProto()
    m.CopyFrom(model)
    m.graph.node.extend(nodes)
    m.graph.initializer.extend(inits)
    m.opset_import.extend(opsets)
    for p in m.metadata_props:
        if meta and p.key in meta:
            p.value = meta[p.key]
    return m


def _loop_graph(iterations: int):
    """A Loop of ``iterations`` adding 1 to a scalar, its result the output ``f``."""
    body = loop_body()
    return helper.make_node("Loop", ["M", "cond", "v0"], ["f_loop"], body=body), [
        numpy_helper.from_array(np.array(iterations, np.int64), "M"),
        numpy_helper.from_array(np.array(True), "cond"), numpy_helper.from_array(np.array(0, np.float32), "v0")]


def _standalone(nodes, inits, output, tmp_path, fname):
    """A graph with inputs wi, wo and output ``f`` made by ``nodes`` (not a fit)."""
    g = helper.make_graph(nodes + [helper.make_node("Identity", [output], ["f"])], "t",
                          [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", 3]) for n in ("wi", "wo")],
                          [helper.make_tensor_value_info("f", TensorProto.FLOAT, None)], initializer=inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", onnx_export.OPSET)])
    m.ir_version = 8
    path = tmp_path / fname
    path.write_bytes(m.SerializeToString())
    return path


def test_the_export_uses_exactly_the_allowed_operators(fit_model):
    assert {n.op_type for n in fit_model.graph.node} == onnx_export.OPERATORS
    assert {n.domain for n in fit_model.graph.node} == {""}


def test_the_files_onnx_export_writes_are_accepted(fit_model, tmp_path):
    path = tmp_path / "f.onnx"
    onnx_export.write(path, nbrdf.load_weights("gold-metallic-paint"), {"source": {"model": "nbrdf"}})
    assert validate.validate_bytes(path.read_bytes(), "gold.onnx")["channels"] == "3"
    meta = validate.check_upload(path, "gold.onnx")
    assert meta["channels"] == "3" and meta["format_version"] == onnx_export.FORMAT_VERSION


def test_a_loop_of_2_62_iterations_is_refused_without_running(fit_model, tmp_path):
    loop, inits = _loop_graph(1 << 62)
    data = _with(fit_model, [loop], inits).SerializeToString()
    with pytest.raises(ValueError, match=r"^loop\.onnx: node 'Loop' is control flow \(Loop\)"):
        validate.validate_bytes(data, "loop.onnx")
    path = tmp_path / "loop.onnx"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=r"^loop\.onnx: node 'Loop' is control flow") as e:
        validate.check_upload(path, "loop.onnx")
    assert str(tmp_path) not in str(e.value)


def test_if_and_graph_attributes_are_refused(fit_model):
    branch = helper.make_graph([], "b", [], [helper.make_tensor_value_info("c_one", TensorProto.FLOAT, [])])
    node_if = helper.make_node("If", ["cond"], ["y"], then_branch=branch, else_branch=branch)
    with pytest.raises(ValueError, match="control flow \\(If\\)"):
        validate.validate_bytes(_with(fit_model, [node_if]).SerializeToString(), "if.onnx")
    sneaky = helper.make_node("Add", ["c_one", "c_one"], ["y"], name="add_g", body=branch)
    with pytest.raises(ValueError, match="node 'add_g' has a subgraph \\(attribute 'body'\\)"):
        validate.validate_bytes(_with(fit_model, [sneaky]).SerializeToString(), "g.onnx")


@pytest.mark.parametrize("change,match", [
    ({"nodes": [helper.make_node("Evil", ["c_one"], ["y"], name="evil", domain="com.example")]},
     "node 'evil' is in the custom domain 'com.example'"),
    ({"opsets": [helper.make_opsetid("com.example", 1)]}, "custom operator domain 'com.example'"),
    ({"nodes": [helper.make_node("Expand", ["c_one", "c_axis1"], ["y"], name="big")]},
     "operator Expand \\(node 'big'\\) is not one a fit uses"),
    ({"meta": {"channels": "4"}}, "output f is \\[.*3\\].*metadata says \\(N, 4\\)"),
    ({"meta": {"channels": "three"}}, "metadata channels 'three' is not a number"),
    ({"meta": {"channels": "1000"}}, "metadata says 1000 channels, 1 to 64 allowed"),
])
def test_foreign_graphs_are_refused(fit_model, change, match):
    with pytest.raises(ValueError, match=match):
        validate.validate_bytes(_with(fit_model, **change).SerializeToString(), "x.onnx")


def test_external_data_is_refused(fit_model):
    m = _with(fit_model)
    t = m.graph.initializer[0]
    t.ClearField("raw_data")
    t.data_location = TensorProto.EXTERNAL
    t.external_data.add(key="location", value="../../etc/passwd")
    with pytest.raises(ValueError, match=f"initialiser {t.name!r} refers to external data"):
        validate.validate_bytes(m.SerializeToString(), "ext.onnx")


def test_an_oversized_initialiser_is_refused(fit_model):
    big = numpy_helper.from_array(np.zeros(limits.ONNX_MAX_INITIALIZER_BYTES // 4 + 1, np.float32), "huge")
    with pytest.raises(limits.LimitExceeded, match="initialisers of more than 16.0 MiB, at most 16 MiB"):
        validate.validate_bytes(_with(fit_model, inits=[big]).SerializeToString(), "big.onnx")
    lying = numpy_helper.from_array(np.zeros(4, np.float32), "lying")
    lying.dims[:] = [1 << 40]
    with pytest.raises(ValueError, match="'lying' declares \\[1099511627776\\] but holds 16 bytes"):
        validate.validate_bytes(_with(fit_model, inits=[lying]).SerializeToString(), "lie.onnx")


def test_garbage_is_refused(tmp_path):
    path = tmp_path / "junk.onnx"
    path.write_bytes(b"\xff" * 1000)
    with pytest.raises(ValueError, match="^junk.onnx: not a readable ONNX file") as e:
        validate.check_upload(path, "junk.onnx")
    assert str(tmp_path) not in str(e.value)


def _unvalidated(path, **kw):
    """The subprocess runner on a graph the validator would refuse (to test the limits)."""
    return limits.run_limited(validate.__name__, [str(path), "--no-validate"], "t.onnx", **kw)


def test_the_first_run_is_held_to_the_memory_limit(tmp_path):
    """Expand of one float to 32768 x 32768 (4 GiB) under a 256 MiB limit."""
    shape = numpy_helper.from_array(np.array([1 << 15, 1 << 15], np.int64), "shape")
    one = numpy_helper.from_array(np.array(1, np.float32), "one")
    path = _standalone([helper.make_node("Expand", ["one", "shape"], ["big"])], [one, shape], "big",
                       tmp_path, "mem.onnx")
    with pytest.raises(limits.LimitExceeded, match="^t.onnx: .*memory limit of 256 MiB"):
        _unvalidated(path, memory_bytes=256 * limits.MIB)


def test_the_first_run_is_held_to_the_time_limits(tmp_path):
    """A Loop of 2^62 iterations runs until the CPU limit (or the wall clock) stops it."""
    loop, inits = _loop_graph(1 << 62)
    path = _standalone([loop], inits, "f_loop", tmp_path, "slow.onnx")
    with pytest.raises(limits.LimitExceeded, match="^t.onnx: checking it ran past the (CPU|time) limit"):
        _unvalidated(path, cpu_s=2, timeout_s=120)
    with pytest.raises(limits.LimitExceeded, match="^t.onnx: checking it ran past the time limit of 3 s"):
        _unvalidated(path, cpu_s=1000, timeout_s=3)


def test_tabulate_load_names_the_upload_nowhere_else(tmp_path):
    """The path-taking loader keeps naming the path (command-line use)."""
    path = tmp_path / "junk.exr"
    path.write_bytes(b"nothing")
    with pytest.raises(ValueError, match="junk.exr: not an OpenEXR file"):
        tabulate.load(path)


def test_check_material_file_by_format(tmp_path):
    path, _ = _table_file(tmp_path, channels=5, wavelengths=[400, 450, 500, 550, 600])
    assert checks.check_material_file(path, "exr", "s.exr") == {"format": "exr", "channels": 5}
    m = tmp_path / "m.binary"
    HalfAngleTable(np.random.default_rng(4).random((90, 90, 180, 3))).save(m)
    assert checks.check_material_file(m, "merl", "m.binary") == {"format": "merl", "channels": 3}
    bad = tmp_path / "nan.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "brdfFormat": exr.FORMAT,
              "brdfShape": np.array([2, 2, 4], np.int32), "brdfThetaHalf": "sqrt", "brdfChannels": "Y"}
    OpenEXR.File(header, {"Y": np.full((4, 4), np.nan, np.float32)}).write(str(bad))
    for fmt, target in (("exr", bad), ("merl", path), ("onnx", bad), ("png", bad)):
        with pytest.raises(ValueError, match=r"^upload\.bin: ") as e:
            checks.check_material_file(target, fmt, "upload.bin")
        assert str(tmp_path) not in str(e.value)


# -- what the tabulate layer keeps in memory ------------------------------------------------


def test_the_tabulate_layer_keeps_no_bake_nobody_holds():
    """A baked spec's tables share one bake while held; none is kept once they are gone (the
    service's memory cache, which counts what it holds, is then the only holder)."""
    spec = {"model": "table", "source": {"model": "lambert", "albedo": 0.25}, "shape": [8, 8, 16]}
    a = models.from_spec(spec)
    b = models.from_spec({**spec, "interpolation": "nearest"})
    assert a.values is b.values
    source = models.registry.parse_spec(spec["source"])  # as the bake cache keys it

    def held() -> bool:  # other tests' bakes, of other sources, may be there too
        return any(json.loads(k)["source"] == source for k in list(tabulate_specs._bakes.keys()))

    assert held()
    values = weakref.ref(a.values)
    del a, b
    gc.collect()
    assert values() is None
    assert not held()
    c = models.from_spec(spec)
    assert models.from_spec(spec).values is c.values  # baked again, shared again


def test_grid_arrays_are_cached_within_their_byte_bound():
    for n in range(4, 60, 4):
        table_module.corner_weights((n, n, 2 * n))
        table_module.above_horizon((n, n, 2 * n))
    big = (256, 64, 160)  # 21 MB of weights, more than half the bound: computed, not kept
    w = table_module.corner_weights(big)
    assert w.shape == big and np.allclose(w.max(), 1.0, atol=0.05)
    kept = table_module._grid_arrays
    assert sum(a.nbytes for a in kept.values()) <= table_module.GRID_CACHE_BYTES
    assert not any(k[1] == big for k in kept)
    w = table_module.corner_weights((90, 90, 180))
    assert table_module.corner_weights((90, 90, 180)) is w  # the common grid is kept


@pytest.mark.parametrize("shape, ok", [
    ([90.0, 90, 180], (90, 90, 180)), ((np.int64(8), 8, 16), (8, 8, 16)), ([float("inf"), 1, 1], None),
    ([float("nan"), 1, 1], None), ([1.5, 2, 2], None), ([True, 2, 2], None), (["8", 8, 8], None),
    ([8, 8], None), ([8, -1, 8], None), ([1 << 13, 1 << 13, 1 << 13], None),
])
def test_bake_shapes_are_integers_before_the_bin_cap(shape, ok):
    """The table layer's shape check converts integral numbers and refuses the rest (a spec's
    shape, checked as a list of integers first, never reaches it as floats)."""
    if ok is not None:
        assert table_module.check_shape(shape) == ok
    else:
        with pytest.raises(ValueError, match="shape"):
            table_module.check_shape(shape)
    if isinstance(shape, list) and any(isinstance(v, float) for v in shape):
        with pytest.raises(ValueError, match=r"table\.shape\[0\]: expected an integer"):
            models.from_spec({"model": "table", "source": {"model": "lambert"}, "shape": shape})
