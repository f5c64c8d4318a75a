"""The "neural" model: an ONNX neural fit (:mod:`brdf.tabulate.neural.onnx_export`) run by onnxruntime.

Parameters
----------
=======  ==============================================  ====  =======  =======
name     meaning                                         unit  range    default
=======  ==============================================  ====  =======  =======
path     the fit's .onnx file                            --    --       --
threads  onnxruntime intra-op threads for one eval call  --    [1, 64]  1
=======  ==============================================  ====  =======  =======

``{"model": "neural", "path": "x.onnx", "threads": 2}``. ``eval`` runs the file's own
graph (coordinate transform included) on float32 unit directions; the base class
validates and masks the input first, so the answer is the graph's wherever the input is
valid. ``sample``/``pdf`` are those of a 90x90x180 half-angle table baked from the net
on first use (:mod:`brdf.tabulate.sampling.sampler`, the table's importance sampler), with the weight
recomputed from the net: weight = f_net cos(theta_i) / pdf.

Known limits: isotropic (as the fits); the sampler follows the baked table, so a feature
narrower than its bins is sampled through the sampler's defensive cosine part; not
energy conserving by construction.
"""

from __future__ import annotations

import json
import os
import threading

import numpy as np

from brdf.models.base import BRDF, Sample
from brdf.models.params import Param, check_spec

from . import onnx_export

MAX_THREADS = 64
DESCRIPTION = "Neural fit in an ONNX file (inputs wi, wo), run with onnxruntime, 1/sr"
#: grid of the table baked for sampling
SAMPLING_SHAPE = (90, 90, 180)
#: rows per onnxruntime call: 2^16 keeps the layers' activations in cache
_CHUNK = 1 << 16

def session(path: str, threads: int = 1):
    """An onnxruntime ``InferenceSession`` of ``path`` (CPU, ``threads`` intra-op threads)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        raise ValueError(f"{path}: onnxruntime cannot load it ({type(e).__name__}: {e})") from None


class NeuralBRDF(BRDF):
    """A neural BRDF fit read from an ONNX file, evaluated by onnxruntime."""

    name = "neural"
    energy_conserving = False
    params = (
        Param("path", "string", "the fit's .onnx file"),
        Param("threads", "int", "onnxruntime intra-op threads for one eval call", "", 1, MAX_THREADS, 1),
    )

    def __init__(self, path, threads: int = 1):
        self.path = os.fspath(path)
        #: the file's metadata properties (strings; see :mod:`brdf.tabulate.neural.onnx_export`)
        self.metadata = onnx_export.read_metadata(self.path)
        try:
            self.channels = int(self.metadata["channels"])
        except ValueError:
            raise ValueError(f"{self.path}: metadata channels {self.metadata['channels']!r} is not a number") from None
        self.threads = int(threads)
        self.session = session(self.path, self.threads)
        out = self.session.get_outputs()[0]
        if out.shape[-1] not in (self.channels, None) and not isinstance(out.shape[-1], str):
            raise ValueError(f"{self.path}: output has {out.shape[-1]} channels, metadata says {self.channels}")
        self._table = None
        self._lock = threading.Lock()

    @property
    def source(self) -> dict:
        try:
            return json.loads(self.metadata.get("source", "{}"))
        except json.JSONDecodeError:
            return {}

    def run(self, wi, wo) -> np.ndarray:
        """The graph on raw float32 (N, 3) inputs, (N, C) float32 (no validation here)."""
        wi = np.ascontiguousarray(wi, dtype=np.float32)
        wo = np.ascontiguousarray(wo, dtype=np.float32)
        if wi.shape[0] <= _CHUNK:
            return self.session.run(["f"], {"wi": wi, "wo": wo})[0]
        return np.concatenate([self.session.run(["f"], {"wi": wi[s:s + _CHUNK], "wo": wo[s:s + _CHUNK]})[0]
                               for s in range(0, wi.shape[0], _CHUNK)])

    def _eval(self, wi, wo):
        return self.run(wi, wo).astype(np.float64)

    # -- sampling through a table baked from the net ------------------------------------
    def table(self):
        """The 90x90x180 table baked from the net (made on first use, then kept)."""
        with self._lock:
            if self._table is None:
                from ..tables.bake import bake

                self._table = bake(self, shape=SAMPLING_SHAPE, error_pairs=0)
            return self._table

    def sample(self, wo, u) -> Sample:
        s = self.table().sample(wo, u)
        ok = s.pdf > 0
        weight = np.zeros_like(s.weight)
        if ok.any():
            f = self.eval(s.wi[ok], np.broadcast_to(np.atleast_2d(np.asarray(wo, dtype=np.float64)),
                                                    s.wi.shape)[ok])
            weight[ok] = f * (s.wi[ok, 2] / s.pdf[ok])[:, None]
        weight = np.where(np.isfinite(weight), weight, 0.0)
        return Sample(s.wi, s.pdf, weight)

    def pdf(self, wi, wo) -> np.ndarray:
        return self.table().pdf(wi, wo)

    def _sample(self, wo, u):
        return tuple(self.sample(wo, u))

    def _pdf(self, wi, wo):
        return self.pdf(wi, wo)

    def __repr__(self) -> str:
        return f"NeuralBRDF({self.path!r}, channels={self.channels})"


def from_spec(spec: dict) -> NeuralBRDF:
    values = check_spec("neural", NeuralBRDF.params, spec)
    brdf = NeuralBRDF(values["path"], threads=values["threads"])
    brdf.spec = {"model": "neural", **values}
    return brdf
