"""ONNX files of neural BRDF fits: the whole evaluation, coordinates included, in one graph.

Graph (inputs ``wi``, ``wo``: (N, 3) float32, local frame, need not be normalised;
output ``f``: (N, C) float32, f_r in 1/sr, no cosine):

    wi, wo <- wi / |wi|, wo / |wo|
    h      =  wi + wo,  rho = sqrt(h_x^2 + h_y^2),  (ct, st) = (h_z, rho) / |h|
    (cp, sp) = (h_x, h_y) / rho  ((1, 0) where rho = 0)
    d      =  R_y(-theta_h) R_z(-phi_h) wi                     (Rusinkiewicz 1998)
    (d_x, d_y) <- -(d_x, d_y) where phi_d is not in [0, pi)    (reciprocity fold, as MERL)
    x      =  [st, 0, ct, d_x, d_y, d_z]                        (h with phi_h = 0, and d)
    z      =  MLP(x): ReLU hidden layers, linear last layer
    f      =  max(exp(z) - 1, 0), 0 where not finite, and 0 unless wi_z > 0 and wo_z > 0

This is the input/output convention of Sztrajman et al. 2021 ("Neural BRDF Representation
and Importance Sampling", sec. 3: Cartesian half and difference vectors, exp(x) - 1
output) and the same transform as :mod:`brdf.models.halfdiff` (no trigonometry: the sines and
cosines of theta_h and phi_h are the components of h). Invalid input (zero length, NaN,
Inf) makes the normalised z component NaN or 0, so the horizon test sends it to 0.

The graph is written with ``onnx.helper`` from the weights (no exporter, no torch), opset
:data:`OPSET`. Metadata properties (strings): ``format_version``, ``source`` (JSON: the
spec, or ``{"file": name, "sha256": hex}``), ``channels``, ``parameters`` (the number of
weights and biases), ``hidden``, ``loss`` (final training loss), ``validation`` (JSON:
``{"E": ..., "log_error": ..., "pairs": ...}``), ``loss_name`` and ``producer``.
"""

from __future__ import annotations

import json
import os

import numpy as np

FORMAT_VERSION = "1"
OPSET = 18
#: the operators :func:`build_model` writes, all in the default domain: the only ones an
#: uploaded fit may use (:mod:`.validate`)
OPERATORS = frozenset({
    "Add", "And", "Cast", "Concat", "Div", "Equal", "Exp", "Gemm", "Greater", "IsInf", "IsNaN", "Less",
    "Max", "Mul", "Not", "Or", "Reciprocal", "ReduceSum", "Relu", "Split", "Sqrt", "Sub", "Where",
})
#: the metadata keys every file of this format carries
METADATA_KEYS = ("format_version", "source", "channels", "parameters", "hidden", "loss", "validation")


def parameter_count(weights) -> int:
    return int(sum(np.asarray(w).size for w in weights))


def _check_weights(weights):
    weights = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
    if len(weights) < 2 or len(weights) % 2:
        raise ValueError("weights: expected [W1, b1, ..., WL, bL]")
    width = 6
    for k in range(0, len(weights), 2):
        W, b = weights[k], weights[k + 1]
        if W.ndim != 2 or W.shape[0] != width or b.shape != (W.shape[1],):
            raise ValueError(f"weights: layer {k // 2 + 1} has shapes {W.shape}, {b.shape}; input width {width}")
        width = W.shape[1]
    return weights


def build_model(weights, metadata: dict | None = None, features_output: bool = False):
    """The ``onnx.ModelProto`` of a fit.

    ``features_output`` adds a second output ``x`` (N, 6): the network input, for tests of
    the in-graph coordinate transform.
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    weights = _check_weights(weights)
    channels = weights[-1].shape[0]
    nodes = []
    inits = []

    def const(name, value):
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np.float32), name))
        return name

    def node(op, inputs, output, **attrs):
        nodes.append(helper.make_node(op, inputs, [output], name=output, **attrs))
        return output

    def idx(name, value):
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np.int64), name))
        return name

    zero, one = const("c_zero", 0.0), const("c_one", 1.0)
    axis1 = idx("c_axis1", [1])

    def norm(src, out):
        sq = node("Mul", [src, src], out + "_sq")
        s = node("ReduceSum", [sq, axis1], out + "_ss", keepdims=1)
        return node("Sqrt", [s], out)

    def unit(src, out):
        return node("Div", [src, norm(src, out + "_len")], out)

    wi = unit("wi", "wi_u")
    wo = unit("wo", "wo_u")
    hs = node("Add", [wi, wo], "h_sum")  # h unnormalised: only ratios of its components are used
    parts = ["hsx", "hsy", "hsz", "wix", "wiy", "wiz", "wox", "woy", "woz"]
    for src, names in ((hs, parts[:3]), (wi, parts[3:6]), (wo, parts[6:])):
        nodes.append(helper.make_node("Split", [src], names, name=names[0] + "_split", axis=1,
                                      num_outputs=3))
    hx, hy, hz = parts[:3]
    wx, wy, wz = parts[3:6]
    woz = parts[8]
    rho2 = node("Add", [node("Mul", [hx, hx], "hx2"), node("Mul", [hy, hy], "hy2")], "rho2")
    rho = node("Sqrt", [rho2], "rho")
    inv_len = node("Reciprocal", [node("Sqrt", [node("Add", [rho2, node("Mul", [hz, hz], "hz2")], "h2")],
                                          "h_len")], "inv_h_len")
    ct = node("Mul", [hz, inv_len], "ct")
    st = node("Mul", [rho, inv_len], "st")
    # (cp, sp) = (h_x, h_y) / rho, and (1, 0) at the pole (rho = 0), without a branch
    pole = node("Cast", [node("Equal", [rho, zero], "at_pole")], "pole", to=TensorProto.FLOAT)
    inv_rho = node("Reciprocal", [node("Add", [rho, pole], "rho_safe")], "inv_rho")
    cp = node("Mul", [node("Add", [hx, pole], "hx_pole"), inv_rho], "cp")
    sp = node("Mul", [hy, inv_rho], "sp")
    # R_z(-phi_h) wi
    x1 = node("Add", [node("Mul", [cp, wx], "cpwx"), node("Mul", [sp, wy], "spwy")], "rx")
    y1 = node("Sub", [node("Mul", [cp, wy], "cpwy"), node("Mul", [sp, wx], "spwx")], "ry")
    # R_y(-theta_h)
    dx = node("Sub", [node("Mul", [ct, x1], "ctx"), node("Mul", [st, wz], "stz")], "dx_raw")
    dz = node("Add", [node("Mul", [st, x1], "stx"), node("Mul", [ct, wz], "ctz")], "dz")
    dy = y1
    # fold phi_d into [0, pi): flip (d_x, d_y) where d_y < 0, or d_y = 0 and d_x < 0
    flip = node("Or", [node("Less", [dy, zero], "dy_neg"),
                       node("And", [node("Equal", [dy, zero], "dy_zero"),
                                    node("Less", [dx, zero], "dx_neg")], "on_pi")], "flip")
    two = const("c_two", 2.0)
    flip_f = node("Cast", [flip], "flip_f", to=TensorProto.FLOAT)
    sign = node("Sub", [one, node("Mul", [flip_f, two], "flip_2")], "fold_sign")
    dxf = node("Mul", [dx, sign], "dx")
    dyf = node("Mul", [dy, sign], "dy")
    zeros = node("Mul", [hy, zero], "zeros_col")
    x = node("Concat", [st, zeros, ct, dxf, dyf, dz], "x", axis=1)
    a = x
    n_layers = len(weights) // 2
    for k in range(n_layers):
        W = const(f"W{k + 1}", weights[2 * k])
        b = const(f"b{k + 1}", weights[2 * k + 1])
        a = node("Gemm", [a, W, b], f"z{k + 1}")
        if k < n_layers - 1:
            a = node("Relu", [a], f"a{k + 1}")
    e = node("Sub", [node("Exp", [a], "expz"), one], "expm1")
    finite = node("Not", [node("Or", [node("IsInf", [e], "e_inf"), node("IsNaN", [e], "e_nan")], "e_bad")],
                  "e_ok")
    up = node("And", [node("Greater", [wz, zero], "wi_up"), node("Greater", [woz, zero], "wo_up")], "up")
    keep = node("And", [up, finite], "keep")
    nodes.append(helper.make_node("Where", [keep, node("Max", [e, zero], "f_pos"), zero], ["f"], name="f"))

    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", 3]) for n in ("wi", "wo")]
    outputs = [helper.make_tensor_value_info("f", TensorProto.FLOAT, ["N", channels])]
    if features_output:
        outputs.append(helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 6]))
    graph = helper.make_graph(nodes, "neural_brdf", inputs, outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="tabulate", producer_version=FORMAT_VERSION)
    model.ir_version = 8  # readable by every onnxruntime since 1.10
    meta = {"format_version": FORMAT_VERSION, "channels": str(channels),
            "parameters": str(parameter_count(weights)),
            "hidden": ",".join(str(w.shape[1]) for w in weights[0:-2:2])}
    for key, value in (metadata or {}).items():
        meta[key] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model)
    return model


def write(path, weights, metadata: dict | None = None) -> None:
    """Write the fit's ONNX file to ``path`` atomically (temporary file, then rename)."""
    model = build_model(weights, metadata)
    path = os.fspath(path)
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        with open(tmp, "wb") as f:
            f.write(model.SerializeToString())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_metadata(path) -> dict:
    """The metadata properties of an ONNX fit (strings); ``ValueError`` naming the file
    if it is missing, not ONNX, or not a file of this format."""
    import onnx

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"{path}: no such file")
    try:
        model = onnx.load(path, load_external_data=False)
    except Exception as e:  # protobuf raises its own DecodeError types
        raise ValueError(f"{path}: not a readable ONNX file ({type(e).__name__}: {e})") from None
    meta = {p.key: p.value for p in model.metadata_props}
    missing = [k for k in ("format_version", "channels") if k not in meta]
    names_in = [i.name for i in model.graph.input]
    if missing or names_in[:2] != ["wi", "wo"] or not model.graph.output:
        raise ValueError(f"{path}: not a neural BRDF fit (expected inputs wi, wo and metadata "
                         f"format_version, channels)")
    if meta["format_version"] != FORMAT_VERSION:
        raise ValueError(f"{path}: format version {meta['format_version']!r}, this reader knows {FORMAT_VERSION!r}")
    return meta
