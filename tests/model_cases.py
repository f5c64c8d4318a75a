"""Representative specs of every registered model, and the viewing directions to test them at.

One place for the generic harness (chi-square, invariants, stress, benchmark) to learn what
to exercise. A model that is registered but has neither cases here nor an entry in
``EXEMPT`` (with the reason) makes ``test_every_registered_model_has_cases`` fail.

* ``CASES[name]`` -- specs that the sampler and invariant tests run on (roughness
  extremes that the chi-square test can still resolve included);
* ``EXTREMES[name]`` -- parameter corners for the stress test (NaN/Inf/negative hunting),
  which need not be sampleable to any statistical accuracy;
* ``THETA_O_DEG`` / ``PHI_O_DEG`` -- viewing elevations for every case, azimuths for
  anisotropic ones (isotropic cases use phi_o = 0).
"""

from __future__ import annotations

import atexit
import functools
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field

import numpy as np

from brdf import models

THETA_O_DEG = (0.0, 60.0, 85.0)
PHI_O_DEG = (0.0, 45.0, 110.0)


@dataclass(frozen=True)
class Case:
    """One spec to test; ``anisotropic`` cases are also tested at several azimuths."""

    label: str
    spec: dict = field(hash=False)
    anisotropic: bool = False

    @property
    def model(self) -> str:
        return self.spec["model"]

    @property
    def id(self) -> str:
        return f"{self.model}:{self.label}"


#: a ``path`` starting with this names a shipped NBRDF fit to export as ONNX on first use
ONNX_EXPORT = "onnx-export-of-nbrdf:"


def _c(label, anisotropic=False, **spec):
    spec = {"model": spec.pop("model"), **spec}
    return Case(label, spec, anisotropic)


CASES: dict[str, tuple[Case, ...]] = {
    "lambert": (
        _c("grey", model="lambert", albedo=0.8),
        _c("rgb", model="lambert", albedo=[0.2, 0.5, 0.9]),
    ),
    "phong": (
        _c("n20", model="phong", kd=0.2, ks=0.5, n=20.0),
        _c("ks1-n1", model="phong", kd=0.0, ks=1.0, n=1.0),
        _c("n500", model="phong", kd=0.1, ks=0.8, n=500.0),
    ),
    "phong-normalized": (
        _c("n50", model="phong-normalized", kd=0.3, ks=0.6, n=50.0),
        _c("n1", model="phong-normalized", kd=0.0, ks=1.0, n=1.0),
        _c("n1000", model="phong-normalized", kd=0.0, ks=1.0, n=1000.0),
    ),
    "blinn-phong": (
        _c("n30", model="blinn-phong", kd=0.2, ks=0.6, n=30.0),
        _c("ks1-n1", model="blinn-phong", kd=0.0, ks=1.0, n=1.0),
        _c("n2000", model="blinn-phong", kd=0.0, ks=1.0, n=2000.0),
    ),
    "ward": (
        _c("iso-0.05", model="ward", rho_d=0.1, rho_s=0.5, alpha_x=0.05, alpha_y=0.05),
        _c("aniso", True, model="ward", rho_d=0.2, rho_s=0.4, alpha_x=0.1, alpha_y=0.4),
    ),
    "ashikhmin-shirley": (
        _c("iso-100", model="ashikhmin-shirley", rd=0.4, rs=0.3, nu=100.0, nv=100.0),
        _c("aniso", True, model="ashikhmin-shirley", rd=0.2, rs=0.5, nu=10.0, nv=1000.0),
    ),
    "oren-nayar": (
        _c("sigma0.35", model="oren-nayar", albedo=0.8, sigma=0.35),
        _c("albedo1-sigma0.3", model="oren-nayar", albedo=1.0, sigma=0.3),  # gains energy at grazing
        _c("sigma-max", model="oren-nayar", albedo=[0.9, 0.6, 0.3], sigma=float(np.pi / 2)),
    ),
    "microfacet": (
        _c("ggx-0.05-Cu", model="microfacet", distribution="ggx", alpha_u=0.05, alpha_v=0.05, ior="Cu"),
        _c("ggx-0.5-Cu", model="microfacet", distribution="ggx", alpha_u=0.5, alpha_v=0.5, ior="Cu"),
        _c("beckmann-0.2-glass", model="microfacet", distribution="beckmann", alpha_u=0.2, alpha_v=0.2, eta=1.5, k=0.0),
        _c("ggx-aniso", True, model="microfacet", distribution="ggx", alpha_u=0.1, alpha_v=0.4, eta=[0.2, 0.9, 1.1], k=[3.9, 2.4, 2.2]),
        _c("beckmann-aniso", True, model="microfacet", distribution="beckmann", alpha_u=0.6, alpha_v=0.08, ior="Au"),
    ),
    "cook-torrance": (
        _c("one-slope", model="cook-torrance", ks=0.6, ka=0.0, rho=0.3, m=[0.2], weights=[1.0], eta=1.5, k=0.0),
        _c("two-slopes", model="cook-torrance", ks=0.8, ka=0.1, rho=0.1, m=[0.1, 0.4], weights=[0.4, 0.6], ior="Cu"),
    ),
    "blinn-torrance-sparrow": (
        _c("gaussian", model="blinn-torrance-sparrow", distribution="gaussian", m=0.2, ks=0.6, kd=0.3, eta=1.5, k=0.0),
        _c("trowbridge-reitz", model="blinn-torrance-sparrow", distribution="trowbridge-reitz", m=0.3, ks=0.7, kd=0.2, eta=[1.3, 1.5, 2.0], k=0.0),
        _c("phong", model="blinn-torrance-sparrow", distribution="phong", m=0.1, ks=0.8, kd=0.1, eta=1.5, k=0.0),
        _c("kd1-ks1-metal", model="blinn-torrance-sparrow", distribution="trowbridge-reitz", m=0.2, ks=1.0, kd=1.0, eta=1.5, k=100.0),
    ),
    "sum": (
        _c("lambert-two-ggx", model="sum",
           terms=[{"model": "lambert", "albedo": [0.3, 0.2, 0.1]},
                  {"model": "microfacet", "alpha": 0.08, "eta": 1.5, "k": 0.0},
                  {"model": "microfacet", "alpha": 0.4, "eta": 1.5, "k": 0.0}],
           scales=[1.0, [0.9, 0.8, 0.7], 0.5]),
        _c("ward-aniso-beckmann", True, model="sum",
           terms=[{"model": "ward", "rho_d": 0.2, "rho_s": 0.3, "alpha_x": 0.1, "alpha_y": 0.3},
                  {"model": "cook-torrance", "ks": 1.0, "rho": 0.0, "m": [0.3], "weights": [1.0], "ior": "Cu"}],
           scales=[1.0, 0.4]),
    ),
    # data-driven representations (tabulate layer)
    "table": (
        _c("baked-ggx-0.3", model="table", shape=[32, 32, 64],
           source={"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "eta": 1.5, "k": 0.0}),
        _c("baked-oren-nayar", model="table", shape=[16, 32, 32],
           source={"model": "oren-nayar", "albedo": 0.7, "sigma": 0.5}),
    ),
    "nbrdf": (
        _c("white-diffuse-bball", model="nbrdf", material="white-diffuse-bball"),
        _c("chrome", model="nbrdf", material="chrome"),
    ),
    # an ONNX fit: the shipped NBRDF weights exported on first use (see ``resolve``)
    "neural": (
        _c("onnx-white-diffuse-bball", model="neural", path=ONNX_EXPORT + "white-diffuse-bball"),
        _c("onnx-gold-metallic-paint", model="neural", path=ONNX_EXPORT + "gold-metallic-paint"),
    ),
}

#: reciprocity tolerance where 1e-9 relative cannot hold: the ONNX graph runs in float32, so
#: (wi, wo) and (wo, wi) reach the network with inputs that differ by rounding (worst ~5e-4)
RECIPROCITY_RTOL: dict[str, float] = {"neural": 2e-3}

#: data-driven models: ``energy_conserving = False`` means "not guaranteed", not "gains energy"
MEASURED = frozenset({"table", "nbrdf", "neural"})

#: parameter corners for the stress test (each a full spec)
EXTREMES: dict[str, tuple[dict, ...]] = {
    "lambert": ({"model": "lambert", "albedo": 0.0}, {"model": "lambert", "albedo": 1.0}),
    "phong": (
        {"model": "phong", "kd": 0.0, "ks": 1.0, "n": 1e6},
        {"model": "phong", "kd": 1.0, "ks": 1.0, "n": 0.0},
    ),
    "phong-normalized": (
        {"model": "phong-normalized", "kd": 0.0, "ks": 1.0, "n": 1e6},
        {"model": "phong-normalized", "kd": 0.5, "ks": 0.5, "n": 0.0},
    ),
    "blinn-phong": (
        {"model": "blinn-phong", "kd": 0.0, "ks": 1.0, "n": 1e6},
        {"model": "blinn-phong", "kd": 0.5, "ks": 0.5, "n": 0.0},
    ),
    "ward": (
        {"model": "ward", "rho_d": 0.0, "rho_s": 1.0, "alpha_x": 1e-4, "alpha_y": 1e-4},
        {"model": "ward", "rho_d": 0.5, "rho_s": 0.5, "alpha_x": 1.0, "alpha_y": 1e-4},
    ),
    "ashikhmin-shirley": (
        {"model": "ashikhmin-shirley", "rd": 0.0, "rs": 1.0, "nu": 1e6, "nv": 1e6},
        {"model": "ashikhmin-shirley", "rd": 1.0, "rs": 0.0, "nu": 0.0, "nv": 1e6},
    ),
    "sum": (
        {"model": "sum", "terms": [{"model": "lambert", "albedo": 1.0},
                                   {"model": "microfacet", "alpha": 1e-4, "eta": 1.0001, "k": 0.0}],
         "scales": [1e6, 1e6]},
        {"model": "sum", "terms": [{"model": "lambert", "albedo": 0.5},
                                   {"model": "ward", "rho_d": 0.0, "rho_s": 1.0, "alpha_x": 1e-4, "alpha_y": 1.0}],
         "scales": [0.0, [0.0, 1.0, 0.0]]},
    ),
    "table": (
        {"model": "table", "shape": [8, 8, 16], "source": {"model": "microfacet", "alpha": 1e-4, "eta": 1.0, "k": 0.0}},
        {"model": "table", "shape": [8, 8, 16], "source": {"model": "lambert", "albedo": 0.0}},
    ),
    "nbrdf": ({"model": "nbrdf", "material": "chrome"}, {"model": "nbrdf", "material": "black-obsidian"}),
    "neural": ({"model": "neural", "path": ONNX_EXPORT + "chrome"},),
    "oren-nayar": (
        {"model": "oren-nayar", "albedo": 1.0, "sigma": 0.0},
        {"model": "oren-nayar", "albedo": 1.0, "sigma": float(np.pi / 2)},
    ),
    "microfacet": tuple(
        {"model": "microfacet", "distribution": d, "alpha_u": au, "alpha_v": av, **ior}
        for d in ("ggx", "beckmann")
        for au, av in ((1e-4, 1e-4), (1.0, 1.0), (1e-4, 1.0))
        for ior in ({"eta": 1.0001, "k": 0.0}, {"eta": 1.0, "k": 0.0}, {"eta": 1.5, "k": 100.0})
    ),
    "cook-torrance": (
        {"model": "cook-torrance", "ks": 1.0, "ka": 0.0, "rho": 0.0, "m": [1e-4], "weights": [1.0], "eta": 1.0001, "k": 0.0},
        {"model": "cook-torrance", "ks": 1.0, "ka": 0.0, "rho": 1.0, "m": [1.0], "weights": [1.0], "eta": 1.0, "k": 0.0},
        {"model": "cook-torrance", "ks": 0.0, "ka": 1.0, "rho": 1.0, "m": [1.0], "weights": [1.0], "eta": 1.0, "k": 0.0},
        {"model": "cook-torrance", "ks": 1.0, "ka": 0.0, "rho": 0.0, "m": [1e-4, 1.0], "weights": [0.5, 0.5], "eta": 1.5, "k": 100.0},
    ),
    "blinn-torrance-sparrow": tuple(
        {"model": "blinn-torrance-sparrow", "distribution": d, "m": m, "ks": 1.0, "kd": 0.0, **idx}
        for d in ("gaussian", "trowbridge-reitz", "phong")
        for m, idx in ((1e-4, {"eta": 1.0001, "k": 0.0}), (1.0, {"eta": 1.0, "k": 0.0}), (0.5, {"eta": 1.5, "k": 100.0}))
    ),
}

#: registered names deliberately not exercised by this harness, with the reason
EXEMPT: dict[str, str] = {
    "auto": "resolves to another registered representation (a table, a fit, the source), each cased itself",
    "rgl": "reads a .bsdf file: tests/test_rgl.py writes its own and runs these checks (chi-square, pdf and "
           "weight of samples, below-horizon and invalid input) on them",
}


def registered() -> set[str]:
    """Every model name ``models.list_models()`` publishes."""
    return {m["model"] for m in models.list_models()}


def all_cases() -> list[Case]:
    return [c for name in sorted(CASES) for c in CASES[name]]


def viewing_angles(case: Case) -> list[tuple[float, float]]:
    """(theta_o, phi_o) in degrees at which ``case`` is tested."""
    phis = PHI_O_DEG if case.anisotropic else (0.0,)
    return [(t, p) for t in THETA_O_DEG for p in phis]


def direction(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def build(case_or_spec):
    """The BRDF of a case (or spec); ``pytest.skip`` while its model is not registered.

    Instances are cached per spec (baked tables take a moment to build); BRDFs are immutable.
    """
    import pytest

    spec = case_or_spec.spec if isinstance(case_or_spec, Case) else case_or_spec
    if spec["model"] not in registered():
        pytest.skip(f"model {spec['model']!r} is not registered")
    return _build(json.dumps(resolve(spec), sort_keys=True))


@functools.lru_cache(maxsize=64)
def _build(spec_json: str):
    return models.from_spec(json.loads(spec_json))


def resolve(spec: dict) -> dict:
    """``spec`` with file placeholders (``ONNX_EXPORT`` + material) replaced by real files."""
    path = spec.get("path")
    if isinstance(path, str) and path.startswith(ONNX_EXPORT):
        spec = {**spec, "path": _onnx_export(path[len(ONNX_EXPORT):])}
    if isinstance(spec.get("source"), dict):
        spec = {**spec, "source": resolve(spec["source"])}
    return spec


@functools.lru_cache(maxsize=None)
def _onnx_export(material: str) -> str:
    """Export the shipped NBRDF fit of ``material`` to an ONNX file in a temporary folder."""
    from brdf.tabulate.neural import nbrdf
    from brdf.tabulate.neural import onnx_export

    folder = _scratch()
    path = os.path.join(folder, f"{material}.onnx")
    onnx_export.write(path, nbrdf.load_weights(material), {"source": {"model": "nbrdf", "material": material}})
    return path


@functools.lru_cache(maxsize=None)
def _scratch() -> str:
    folder = tempfile.mkdtemp(prefix="brdf-model-cases-")
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder
