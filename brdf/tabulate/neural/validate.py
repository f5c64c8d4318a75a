"""Checks of an uploaded ONNX neural fit before it is ever run, and its first run in a
child process with time and memory limits.

A file of the ``neural`` model must be a graph as :mod:`.onnx_export` writes it: only its
operators (:data:`.onnx_export.OPERATORS`), the default ONNX domain at its opset, no
functions, no subgraphs (Loop, If, Scan or any graph-valued attribute), no external or
sparse data, initialisers of its types within a size limit, inputs ``wi``, ``wo`` (N, 3)
float and one output ``f`` (N, C) float whose C, after strict shape inference, is the
``channels`` of the metadata. Such a graph has no loop: its cost is linear in N and in
the size of its weights. :func:`validate_bytes` checks all of that without running
anything; :func:`check_upload` does it, and a first run on 64 directions, in a child
process (:func:`brdf.tabulate.limits.run_limited`), so that neither a parser bug nor a
graph can take more than the child's limits from the caller.

Errors are ``ValueError`` (``LimitExceeded`` for a limit) naming the file by the ``name``
given, never by a path of the server.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .. import limits
from . import onnx_export

#: rows of the first run
FIRST_RUN_ROWS = 64
_CONTROL_FLOW = {"Loop", "If", "Scan", "SequenceMap"}
_DEFAULT_DOMAINS = ("", "ai.onnx")


def _tensor_bytes(t, name: str, what: str) -> int:
    from onnx import TensorProto

    itemsize = {TensorProto.FLOAT: 4, TensorProto.INT64: 8}.get(t.data_type)
    if t.data_location == TensorProto.EXTERNAL or len(t.external_data):
        raise ValueError(f"{name}: {what} {t.name!r} refers to external data (a fit keeps its weights inside)")
    if itemsize is None:
        raise ValueError(f"{name}: {what} {t.name!r} has data type {t.data_type}; a fit has float32 and int64 only")
    if any(d < 0 for d in t.dims):
        raise ValueError(f"{name}: {what} {t.name!r} has negative dimensions {list(t.dims)}")
    n = int(np.prod([int(d) for d in t.dims], dtype=object))
    stored = len(t.raw_data) if t.raw_data else (len(t.float_data) * 4 if t.data_type == TensorProto.FLOAT
                                                   else len(t.int64_data) * 8)
    if stored != n * itemsize:
        raise ValueError(f"{name}: {what} {t.name!r} declares {list(t.dims)} but holds {stored} bytes")
    return n * itemsize


def _value_info(vi, name: str):
    """(elem type, shape dims) of a graph input/output; dims are ints or names."""
    tt = vi.type.tensor_type
    if not vi.type.HasField("tensor_type"):
        raise ValueError(f"{name}: {vi.name!r} is not a tensor")
    dims = [d.dim_value if d.HasField("dim_value") else d.dim_param for d in tt.shape.dim]
    return tt.elem_type, dims


def validate_model(model, name: str, *, max_nodes: int = limits.ONNX_MAX_NODES,
                   max_initializer_bytes: int = limits.ONNX_MAX_INITIALIZER_BYTES,
                   max_channels: int = limits.ONNX_MAX_CHANNELS) -> dict:
    """Check an ``onnx.ModelProto`` as described in the module docstring; return its
    metadata properties (strings) with ``channels`` checked; ``ValueError`` naming ``name``."""
    import onnx
    from onnx import AttributeProto, TensorProto

    for op in model.opset_import:
        if op.domain not in _DEFAULT_DOMAINS:
            raise ValueError(f"{name}: custom operator domain {op.domain!r}; only the default ONNX domain is allowed")
        if op.version != onnx_export.OPSET:
            raise ValueError(f"{name}: ONNX opset {op.version}, a fit is written at opset {onnx_export.OPSET}")
    if len(model.functions):
        raise ValueError(f"{name}: the file defines functions; a fit has none")
    if len(model.training_info):
        raise ValueError(f"{name}: the file has training information; a fit has none")
    graph = model.graph
    if len(graph.sparse_initializer):
        raise ValueError(f"{name}: sparse initialisers; a fit has none")
    if len(graph.node) > max_nodes:
        raise limits.LimitExceeded(f"{name}: {len(graph.node)} nodes, at most {max_nodes} allowed")
    for node in graph.node:
        label = f"node {node.name or node.op_type!r}"
        if node.domain not in _DEFAULT_DOMAINS:
            raise ValueError(f"{name}: {label} is in the custom domain {node.domain!r}; "
                             "only the default ONNX domain is allowed")
        if node.op_type in _CONTROL_FLOW:
            raise ValueError(f"{name}: {label} is control flow ({node.op_type}); a fit has none")
        for a in node.attribute:
            if a.type in (AttributeProto.GRAPH, AttributeProto.GRAPHS) or a.HasField("g") or len(a.graphs):
                raise ValueError(f"{name}: {label} has a subgraph (attribute {a.name!r}); a fit has none")
            if a.type in (AttributeProto.TENSOR, AttributeProto.TENSORS, AttributeProto.SPARSE_TENSOR):
                raise ValueError(f"{name}: {label} has a tensor attribute {a.name!r}; a fit has none")
        if node.op_type not in onnx_export.OPERATORS:
            raise ValueError(f"{name}: operator {node.op_type} ({label}) is not one a fit uses "
                             f"(allowed: {', '.join(sorted(onnx_export.OPERATORS))})")
    total = 0
    for t in graph.initializer:
        total += _tensor_bytes(t, name, "initialiser")
        if total > max_initializer_bytes:
            raise limits.LimitExceeded(f"{name}: initialisers of more than {total / limits.MIB:.1f} MiB, "
                                       f"at most {max_initializer_bytes / limits.MIB:g} MiB allowed")
    meta = {p.key: p.value for p in model.metadata_props}
    if meta.get("format_version") != onnx_export.FORMAT_VERSION:
        raise ValueError(f"{name}: not a neural BRDF fit of format {onnx_export.FORMAT_VERSION} "
                         f"(metadata format_version is {meta.get('format_version')!r})")
    try:
        channels = int(meta.get("channels", ""))
    except ValueError:
        raise ValueError(f"{name}: metadata channels {meta.get('channels')!r} is not a number") from None
    if not 1 <= channels <= max_channels:
        raise limits.LimitExceeded(f"{name}: metadata says {channels} channels, 1 to {max_channels} allowed")
    inits = {t.name for t in graph.initializer}
    inputs = [vi for vi in graph.input if vi.name not in inits]
    if [vi.name for vi in inputs] != ["wi", "wo"]:
        raise ValueError(f"{name}: inputs {[vi.name for vi in inputs]}, a fit has wi, wo")
    for vi in inputs:
        elem, dims = _value_info(vi, name)
        if elem != TensorProto.FLOAT or len(dims) != 2 or dims[1] != 3:
            raise ValueError(f"{name}: input {vi.name} is not (N, 3) float32")
    if [vi.name for vi in graph.output] != ["f"]:
        raise ValueError(f"{name}: outputs {[vi.name for vi in graph.output]}, a fit has f")
    try:
        onnx.checker.check_model(model)
        inferred = onnx.shape_inference.infer_shapes(model, strict_mode=True)
    except Exception as e:  # onnx raises ValidationError / InferenceError
        raise ValueError(f"{name}: not a valid ONNX graph ({type(e).__name__}: {e})") from None
    elem, dims = _value_info(inferred.graph.output[0], name)
    if elem != TensorProto.FLOAT or len(dims) != 2 or dims[1] != channels:
        raise ValueError(f"{name}: output f is {dims} of type {elem}; metadata says (N, {channels}) float32")
    meta["channels"] = str(channels)
    return meta


def validate_bytes(data: bytes, name: str, **limit_kw) -> dict:
    """Parse ``data`` as ONNX and :func:`validate_model` it (runs nothing)."""
    import onnx

    try:
        model = onnx.load_model_from_string(data)
    except Exception as e:  # protobuf raises its own DecodeError types
        raise ValueError(f"{name}: not a readable ONNX file ({type(e).__name__})") from None
    return validate_model(model, name, **limit_kw)


def first_run(data: bytes, name: str, channels: int | None) -> None:
    """Run the graph once on :data:`FIRST_RUN_ROWS` directions in this process and check
    that ``f`` is (rows, channels) float32, finite and non-negative."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        sess = ort.InferenceSession(data, sess_options=opts, providers=["CPUExecutionProvider"])
        rng = np.random.default_rng(0)
        wi, wo = (np.abs(rng.standard_normal((FIRST_RUN_ROWS, 3))).astype(np.float32) for _ in range(2))
        out = sess.run(None, {"wi": wi, "wo": wo})[0]
    except MemoryError:
        raise
    except Exception as e:  # onnxruntime raises its own exception types
        text = str(e)
        if "bad_alloc" in text or "allocate" in text.lower():
            raise MemoryError(text) from None
        raise ValueError(f"onnxruntime cannot run it ({type(e).__name__}: {text[:500]})") from None
    want = (FIRST_RUN_ROWS, channels)
    if channels is not None and (out.shape != want or out.dtype != np.float32):
        raise ValueError(f"its first run gave {out.dtype} {list(out.shape)}, expected float32 {list(want)}")
    if not (np.all(np.isfinite(out)) and np.all(out >= 0)):
        raise ValueError("its first run gave negative or non-finite values")


def check_upload(path, name: str, *, timeout_s: float = limits.CHILD_TIMEOUT_S, cpu_s: int = limits.CHILD_CPU_S,
                 memory_bytes: int = limits.CHILD_MEMORY_BYTES, **limit_kw) -> dict:
    """Validate the ONNX file at ``path`` and run it once, in a child process with
    ``timeout_s`` wall clock (then killed), ``cpu_s`` CPU seconds and ``memory_bytes`` of
    address space; return its metadata (strings). ``ValueError`` naming ``name`` (never
    ``path``) when the file is refused. ``limit_kw``: those of :func:`validate_model`."""
    answer = limits.run_limited(__name__, [str(path), "--limits", json.dumps(limit_kw)], name,
                                timeout_s=timeout_s, cpu_s=cpu_s, memory_bytes=memory_bytes)
    return answer["metadata"]


def _child(argv) -> dict:
    p = argparse.ArgumentParser(prog=__name__)
    p.add_argument("path")
    p.add_argument("--memory", type=int, required=True)
    p.add_argument("--cpu", type=int, required=True)
    p.add_argument("--limits", default="{}")
    p.add_argument("--no-validate", action="store_true", help="run without validating (to test the limits)")
    args = p.parse_args(argv)
    import onnx  # noqa: F401  (imported before the limits: they bound what the file adds)
    import onnxruntime  # noqa: F401

    limits.apply_child_limits(args.memory, args.cpu)
    try:
        with open(args.path, "rb") as f:
            data = f.read()
        meta = {} if args.no_validate else validate_bytes(data, "the file", **json.loads(args.limits))
        first_run(data, "the file", int(meta["channels"]) if meta else None)
    except limits.LimitExceeded as e:
        return {"ok": False, "limit": True, "error": str(e).removeprefix("the file: ")}
    except MemoryError:
        return {"ok": False, "limit": True,
                "error": f"its first run needs more than the memory limit of {args.memory / limits.MIB:g} MiB"}
    except (ValueError, OSError) as e:
        return {"ok": False, "error": str(e).removeprefix("the file: ")}
    return {"ok": True, "metadata": meta}


if __name__ == "__main__":
    sys.stdout.write(json.dumps(_child(sys.argv[1:])) + "\n")
