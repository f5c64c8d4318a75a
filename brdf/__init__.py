"""brdf: measured-BRDF tabulation and importance sampling.

The layers, importing only to the right: :mod:`brdf.service` (the HTTP service) ->
:mod:`brdf.tabulate` (tables, formats, sampling, neural fits, the command line) ->
:mod:`brdf.models` (the one BRDF interface, its math and the analytic models).

>>> from brdf import models
>>> brdf = models.from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.2})

Importing the package points numba's cache at a folder named for the package's kernel
sources, before any kernel module loads (:mod:`brdf.kernel_cache`: a changed helper of
one module never leaves a stale compilation in another).
"""

from . import kernel_cache

kernel_cache.configure()
