"""``brdf bake SOURCE... --out DIR --format rgl``: sources as RGL ``.bsdf`` files.

The bake command's machinery (:mod:`brdf.tabulate.cli`: sources, shards, ``--jobs``, the
batch that keeps going past bad sources) calls the two functions here for ``--format rgl``.
Each output is ``DIR/<id>.bsdf``, a spectral file with the ``rgb`` field as well (for
Mitsuba 3's spectral variants and pbrt-v4), made by :mod:`brdf.tabulate.rgl.write` at its
default resolutions, written atomically. The grid is the writer's own, so the table options
of ``brdf bake`` (``--shape``, ``--max-error``, ``--theta-h``, ``--symmetry``) do not apply;
anisotropic sources are written with their ``phi_i`` nodes.
"""

from __future__ import annotations

#: the file name ending of ``--format rgl`` outputs
EXTENSION = ".bsdf"


def is_complete(path) -> bool:
    """Whether ``path`` is already an output of ``--format rgl``: a ``.bsdf`` file that the
    reader accepts (every field checked) and that is spectral, as this command writes it."""
    from .model import read

    try:
        _, spectral, _ = read(path)
    except (OSError, ValueError):
        return False
    return spectral


def bake(job, path) -> None:
    """Write ``job`` (a :class:`brdf.tabulate.cli.Job`: a spec, or a table file) as a
    spectral ``.bsdf`` file at ``path``, atomically (:func:`brdf.tabulate.rgl.write.write`)."""
    from . import write

    spec = job.spec if job.spec is not None else {"model": "table", "path": job.path}
    write.write(spec, path, spectral=True)
