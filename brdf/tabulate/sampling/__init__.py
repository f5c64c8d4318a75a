"""Importance sampling of half-angle tables: the sampler (:mod:`.sampler`) and its compiled
kernels (:mod:`.kernels`)."""
