"""Importance sampling of half-angle tables: the 3D sampler (:mod:`.sampler`) and its compiled
kernels (:mod:`.kernels`); the view-node sampler of 4D (anisotropic) tables and of any BRDF
(:mod:`.anisotropic`, kernels in :mod:`.kernels4d`)."""
