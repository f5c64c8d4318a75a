"""Compiled (numba) kernels: the one runtime source of every formula of the model layer.

Each model kernel fuses the input handling of :class:`brdf.models.base.BRDF` (normalise,
reject zero/NaN/Inf and below-horizon directions, clamp the uniforms) with a model's
evaluation, pdf or sampling, looping over rows in parallel with scalar math inside
(``fastmath=False``: results match the numpy references in ``tests/`` to rounding).
The shared scalar math lives in modules of its own and is inlined where it is used:

* :mod:`.directions` -- normalisation of a direction (``_normalize``), the rows of a
  model's arguments (``unit_pair``, ``unit_sample_row``), the half vector;
* :mod:`.halfdiff` -- Rusinkiewicz half/difference angles, both ways;
* :mod:`.warps` -- sample warps, each beside its pdf;
* :mod:`.lobes` -- the two-lobe (diffuse + specular) mixture;
* :mod:`.empirical` -- Lambert, the Phong family, Ward, Ashikhmin-Shirley, Oren-Nayar;
* :mod:`.results` -- writing a representation's ``_eval`` rows into its answer;
* the microfacet family's distributions, Fresnel and special functions.
"""
