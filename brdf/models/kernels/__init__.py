"""Compiled (numba) kernels.

Each kernel fuses the input handling of :class:`brdf.models.base.BRDF` (normalise, reject
zero/NaN/Inf and below-horizon directions, clamp the uniforms) with a model's
evaluation, pdf or sampling, looping over rows in parallel with scalar math inside
(``fastmath=False``: results match the numpy reference path to rounding).
"""
