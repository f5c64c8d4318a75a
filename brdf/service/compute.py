"""The work behind the query routes, run in a worker thread (never on the event loop).

Each function takes a built BRDF and plain arrays and calls only the public BRDF
interface (``eval`` / ``pdf`` / ``eval_pdf`` / ``sample``), so every representation --
analytic, table, neural -- is served the same way.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from brdf.models import frame

from . import codec

#: table export formats: name -> file suffix understood by ``HalfAngleTable.save``
TABLE_FORMATS = {"exr": ".exr", "merl": ".binary", "rgl": ".bsdf"}
#: largest table (cells) the table route will bake on request
MAX_TABLE_CELLS = 90 * 90 * 180 * 4
#: rows of the warm-up queries of :func:`prepare`: above the models' thresholds for running
#: their kernels in parallel, so that a large first query compiles nothing more
WARM_ROWS = 4096


def eval_pairs(brdf, wi, wo, cosine: bool = False) -> np.ndarray:
    """f(wi, wo), (N, C); times cos theta_i (of the unit wi) when ``cosine``."""
    f = brdf.eval(wi, wo)
    return _times_cosine(f, wi) if cosine else f


def eval_pdf_pairs(brdf, wi, wo, cosine: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(f, pdf) of :meth:`brdf.models.base.BRDF.eval_pdf`; f times cos theta_i when ``cosine``."""
    f, p = brdf.eval_pdf(wi, wo)
    return (_times_cosine(f, wi) if cosine else f), p


def _times_cosine(f: np.ndarray, wi) -> np.ndarray:
    return f * frame.cos_theta_clamped(wi)[:, None]  # a one-row wi broadcasts


def uniforms(seed: int, count: int) -> np.ndarray:
    """``count`` uniform triples in [0, 1) from a seeded generator (PCG64)."""
    return np.random.default_rng(seed).random((count, 3))


def prepare(brdf, needs) -> float:
    """Build what the operations in ``needs`` use; returns the seconds it took.

    A representation with lazily built structures (e.g. a table's sampling
    distribution) may define ``prepare(needs)``; otherwise one tiny query per operation
    triggers any lazy work.
    """
    t0 = time.perf_counter()
    hook = getattr(brdf, "prepare", None)
    if callable(hook):
        hook(tuple(needs))
    else:
        w = np.array([[0.0, 0.0, 1.0]])
        if "eval" in needs:
            brdf.eval(w, w)
        if "pdf" in needs:
            brdf.pdf(w, w)
        if "sample" in needs:
            brdf.sample(w, np.full((1, 3), 0.5))
    # binary queries hand the models float32 views of their body (a single row of which is
    # contiguous, more are not), which take compiled variants of their own, and large
    # batches the parallel ones: build them too
    for n in (1, WARM_ROWS):
        rows = np.tile(np.array([0, 0, 1, 0, 0, 1], dtype="<f4"), n)
        wi, wo = codec.pair_views(rows.tobytes())
        if "eval" in needs:
            eval_pairs(brdf, wi, wo, cosine=True)
            eval_pdf_pairs(brdf, wi, wo)
        if "pdf" in needs:
            brdf.pdf(wi, wo)
        if "sample" in needs:
            brdf.sample(*codec.decode_pairs(np.tile(np.float32([0, 0, 1, 0.5, 0.5, 0.5]), n).tobytes()))
    return time.perf_counter() - t0


def default_shape_4d() -> tuple[int, int, int, int]:
    """The shape an anisotropic material is baked at when none is asked."""
    from brdf.tabulate.tables.table4d import DEFAULT_SHAPE

    return tuple(DEFAULT_SHAPE)


def export_table(brdf, fmt: str, shape: tuple[int, ...] | None) -> bytes:
    """The BRDF as a table file: a half-angle table (baked unless it already is one of that
    shape; 4D for a 4-entry shape or, without one, for an anisotropic BRDF), or an RGL
    ``.bsdf`` file (:func:`brdf.tabulate.rgl.write.write`, its own grids)."""
    from brdf import tabulate  # the table layer is only needed here

    if fmt not in TABLE_FORMATS:
        raise ValueError(f"format: {fmt!r} is not one of {sorted(TABLE_FORMATS)}")
    if shape is not None and int(np.prod(shape)) > MAX_TABLE_CELLS:
        raise ValueError(f"shape: {list(shape)} has more than {MAX_TABLE_CELLS} cells")
    with tempfile.TemporaryDirectory(prefix="brdf-table-") as tmp:
        path = Path(tmp) / f"table{TABLE_FORMATS[fmt]}"
        if fmt == "rgl":
            from brdf.tabulate.rgl import write

            write.write(brdf, str(path))
            return path.read_bytes()
        if shape is None and not brdf.isotropic and not hasattr(brdf, "save"):
            shape = default_shape_4d()
        table = brdf
        if not hasattr(brdf, "save") or (shape is not None and tuple(getattr(brdf, "shape", ())) != tuple(shape)):
            if shape is not None and len(shape) == 4:
                from brdf.tabulate.tables import table4d

                found = table4d.asymmetry(brdf, "orthotropic")
                mirrored = max(found["mirror x"], found["mirror y"]) <= table4d.MAX_ASYMMETRY
                table = table4d.bake(brdf, shape=shape, symmetry="orthotropic" if mirrored else "general")
            else:
                table = tabulate.bake(brdf, shape=shape) if shape is not None else tabulate.bake(brdf)
        table.save(str(path))
        return path.read_bytes()
