"""``brdf stress`` and :func:`brdf.tabulate.stress.run_stress`.

Test-only models, each a Lambert BRDF (albedo 0.5, cosine sampling) with one planted
defect, are registered for the test only (the registry's public ``register``; removed
afterwards): each defect kind is found, by ``run_stress`` and by the command (exit 1), and
the unplanted control is clean. Real models report no defect, the tolerances are no looser
than those of the invariant and stress tests (their constants are compared), the reference
quadrature is checked against closed forms, the chunked huge batch's memory is bounded by
its chunk (measured, not timed), bad input exits 2 with one line, ``--out`` is atomic, and
the whole registry's default report is clean.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from brdf import models
from brdf.models import registry
from brdf.models.base import BRDF, Sample
from brdf.service.cli import main
from brdf.tabulate import stress

#: small runs: the planted defects show at any size
QUICK = {"pairs": 2048, "huge_rows": 1 << 12, "chunk_rows": 1 << 11}
CLI_QUICK = ["--pairs", "2048", "--huge-rows", "4096"]
ALBEDO = 0.5


def _up(w):
    """(N, 3) float64 copy of a direction argument (for the planted models' public methods)."""
    return np.atleast_2d(np.asarray(w, dtype=np.float64))


class Control(BRDF):
    """Lambert, albedo 0.5: the base class's cosine sampling, no defect."""

    name = "planted-control"
    params = ()

    def __init__(self, wavelengths=None):
        pass

    def _eval(self, wi, wo):
        return np.full((wi.shape[0], self.channels), ALBEDO / np.pi)


class NegativeAtGrazing(Control):
    name = "planted-negative"

    def _eval(self, wi, wo):
        f = super()._eval(wi, wo)
        f[(wi[:, 2] < 0.05) | (wo[:, 2] < 0.05)] = -1e-3
        return f


class InfiniteAtPole(Control):
    name = "planted-nonfinite"

    def _eval(self, wi, wo):
        f = super()._eval(wi, wo)
        f[wi[:, 2] > 0.9999] = np.inf
        return f


class PdfDisagrees(Control):
    """The sampler reports 1.25 times the density that ``pdf()`` gives (weights consistent)."""

    name = "planted-pdf"

    def _sample(self, wo, u):
        wi, pdf, _ = super()._sample(wo, u)
        pdf = 1.25 * pdf
        return wi, pdf, self._weight(wi, wo, pdf)


class WeightDisagrees(Control):
    name = "planted-weight"

    def _sample(self, wo, u):
        wi, pdf, w = super()._sample(wo, u)
        return wi, pdf, 1.01 * w


class NotReciprocal(Control):
    name = "planted-reciprocity"

    def _eval(self, wi, wo):
        return np.repeat((ALBEDO / np.pi * (1.0 + 0.5 * wi[:, 0]))[:, None], self.channels, axis=1)


class GainsEnergy(Control):
    """Lambert with albedo 1.2 that claims energy conservation."""

    name = "planted-albedo"

    def _eval(self, wi, wo):
        return np.full((wi.shape[0], self.channels), 1.2 / np.pi)


class GainsEnergyHonestly(GainsEnergy):
    """The same, declaring ``energy_conserving = False``: not a defect."""

    name = "planted-albedo-declared"
    energy_conserving = False


class AnswersInvalid(Control):
    """eval skips the input checks: NaN/Inf/zero rows get f = 0.5 / pi."""

    name = "planted-invalid"

    def eval(self, wi, wo):
        wi, wo = np.broadcast_arrays(_up(wi), _up(wo))
        return np.full((wi.shape[0], self.channels), ALBEDO / np.pi)


class AnswersBelow(Control):
    """eval mirrors below-horizon directions up (invalid rows still give 0)."""

    name = "planted-below"

    def eval(self, wi, wo):
        return super().eval(np.abs(_up(wi)), np.abs(_up(wo)))


class Float32Differs(Control):
    """float32 rows answered 1e-6 relative off their float64 copy."""

    name = "planted-float32"

    def eval(self, wi, wo):
        f = super().eval(wi, wo)
        return f * (1 + 1e-6) if np.asarray(wi).dtype == np.float32 else f


class SampleNotUnit(Control):
    name = "planted-bad-sample"

    def _sample(self, wo, u):
        wi, pdf, w = super()._sample(wo, u)
        return 1.5 * wi, pdf, w


class Warns(Control):
    name = "planted-warnings"

    def _eval(self, wi, wo):
        np.log(np.zeros(1))  # divide by zero: a RuntimeWarning
        return super()._eval(wi, wo)


class Raises(Control):
    name = "planted-errors"

    def sample(self, wo, u):
        raise RuntimeError("planted failure")


class Hungry(Control):
    """Allocates 8 KiB a row per eval call: the huge batch's memory is over the bound."""

    name = "planted-memory"

    def _eval(self, wi, wo):
        scratch = np.ones((wi.shape[0], 1024))
        return super()._eval(wi, wo) * scratch[:, :1]


#: planted model -> the counts it must (only) raise
PLANTED = {
    NegativeAtGrazing: {"negative"},
    InfiniteAtPole: {"nonfinite"},
    PdfDisagrees: {"pdf_mismatch"},
    WeightDisagrees: {"weight_mismatch"},
    NotReciprocal: {"reciprocity"},
    GainsEnergy: {"albedo_over_1"},
    AnswersInvalid: {"invalid_nonzero", "below_horizon_nonzero"},
    AnswersBelow: {"below_horizon_nonzero"},
    Float32Differs: {"float32_mismatch"},
    SampleNotUnit: {"bad_sample"},
    Warns: {"warnings"},
    Raises: {"errors"},
    Hungry: {"memory"},
}


@pytest.fixture
def planted():
    """Register the test-only models, and remove them after."""
    classes = [Control, GainsEnergyHonestly, *PLANTED]
    for cls in classes:
        registry.register(cls)
    try:
        yield
    finally:
        for cls in classes:
            registry.unregister(cls.name)
    assert not {c.name for c in classes} & set(registry.all_names())


def test_control_is_clean(planted):
    report = stress.run_stress([{"model": "planted-control"}, {"model": "planted-albedo-declared"}], **QUICK)
    assert report.defects == 0, report.to_markdown()
    assert report.models[1].figures["albedo_quadrature"] == pytest.approx(1.2, abs=1e-3)


@pytest.mark.parametrize("cls", list(PLANTED), ids=lambda c: c.name)
def test_each_planted_defect_is_found(planted, cls):
    kw = dict(QUICK)
    if cls is Hungry:  # the bound is per chunk row; the model's scratch is 4x over it
        kw.update(huge_rows=1 << 13, chunk_rows=1 << 12)
    report = stress.run_stress([{"model": cls.name}], **kw)
    (m,) = report.models
    found = {k for k, v in m.counts.items() if v}
    assert found == PLANTED[cls], (found, m.notes)
    assert report.defects == m.defects > 0
    assert m.name == f"{cls.name}:0" and m.spec == {"model": cls.name}


def test_cli_reports_planted_defect_exit_1(planted, tmp_path, capsys):
    src = tmp_path / "planted.json"
    src.write_text(json.dumps([{"id": "grazing", "spec": {"model": "planted-negative"}},
                               {"id": "clean", "spec": {"model": "planted-control"}}]))
    assert main(["stress", str(src), *CLI_QUICK]) == 1
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| `grazing`"))
    negative = stress.COUNTS.index("negative")
    assert int(row.split("|")[2 + negative].strip()) > 0
    clean = next(line for line in out.splitlines() if line.startswith("| `clean`"))
    assert "| **0** |" in clean
    assert main(["stress", str(src), "--json", *CLI_QUICK]) == 1
    data = json.loads(capsys.readouterr().out)
    by = {m["name"]: m for m in data["models"]}
    assert by["grazing"]["counts"]["negative"] > 0 and by["grazing"]["defects"] > 0
    assert by["clean"]["defects"] == 0 and data["defects"] == by["grazing"]["defects"]


def test_real_models_are_clean(tmp_path, capsys):
    specs = [{"model": "lambert", "albedo": [0.2, 0.5, 0.9]},
             {"model": "microfacet", "alpha": 0.2, "ior": "Cu"},
             {"model": "oren-nayar", "albedo": 0.9, "sigma": 0.4}]
    report = stress.run_stress(specs, names=["grey", "copper", "clay"], huge_rows=1 << 16)
    assert [m.name for m in report.models] == ["grey", "copper", "clay"]
    assert report.defects == 0, report.to_markdown()
    data = json.loads(report.to_json())
    assert data["defects"] == 0 and len(data["models"]) == 3
    assert data["settings"]["sample_rtol"] == stress.SAMPLE_RTOL
    copper = data["models"][1]
    assert copper["figures"]["albedo_quadrature"] < 1 and copper["figures"]["reciprocity_error"] < 1e-9
    # through the command, with --out: a table file and a material id as SOURCEs
    from brdf import tabulate

    table = tmp_path / "grey.exr"
    tabulate.save(tabulate.bake({"model": "lambert", "albedo": 0.4}, shape=(8, 8, 16), error_pairs=0), str(table))
    out = tmp_path / "report.md"
    assert main(["stress", str(table), "white-diffuse-bball", "--out", str(out), *CLI_QUICK]) == 0
    text = out.read_text()
    assert "**0 defects** in 2 BRDFs" in text and "`grey`" in text and "`white-diffuse-bball`" in text
    assert capsys.readouterr().out == ""
    assert sorted(os.listdir(tmp_path)) == ["grey.exr", "report.md"]


@pytest.mark.parametrize("argv, message", [
    (["no-such-material"], "no-such-material"),
    (["missing.json"], "missing.json"),
    (["missing.onnx"], "missing.onnx"),
    (["BAD_JSON"], "not valid JSON"),
    (["BAD_SPEC"], "lambert.albedo"),
    (["lambert-file", "--pairs", "0"], "--pairs"),
    (["lambert-file", "--huge-rows", "-1"], "--huge-rows"),
    (["lambert-file", "--out", "NO_FOLDER"], "--out"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    files = {"BAD_JSON": ("bad.json", "{not json"),
             "BAD_SPEC": ("bad-spec.json", json.dumps({"id": "x", "spec": {"model": "lambert", "albedo": 7}})),
             "lambert-file": ("grey.json", json.dumps({"id": "grey", "spec": {"model": "lambert"}}))}
    args = []
    for a in argv:
        if a in files:
            name, text = files[a]
            (tmp_path / name).write_text(text)
            a = str(tmp_path / name)
        elif a == "NO_FOLDER":
            a = str(tmp_path / "no" / "such" / "report.md")
        elif a.endswith((".json", ".onnx")):
            a = str(tmp_path / a)
        args.append(a)
    assert main(["stress", *CLI_QUICK, *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("brdf: error:") and message in err[0], err


def test_out_is_written_atomically(tmp_path, monkeypatch, capsys):
    src = tmp_path / "grey.json"
    src.write_text(json.dumps({"id": "grey", "spec": {"model": "lambert"}}))
    out = tmp_path / "report.json"
    out.write_text("previous")

    def fail(a, b):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(stress.os, "replace", fail)
    assert main(["stress", str(src), "--json", "--out", str(out), *CLI_QUICK]) == 2
    assert out.read_text() == "previous"
    assert sorted(os.listdir(tmp_path)) == ["grey.json", "report.json"]
    monkeypatch.undo()
    assert main(["stress", str(src), "--json", "--out", str(out), *CLI_QUICK]) == 0
    assert json.loads(out.read_text())["models"][0]["name"] == "grey"
    assert sorted(os.listdir(tmp_path)) == ["grey.json", "report.json"]


def test_huge_batch_memory_is_bounded_by_the_chunk():
    """The peak of traced allocations of a chunked batch does not grow with the batch (16x
    more rows), and stays within the stated bound; an unchunked batch of the larger size
    would need more than the bound for its inputs alone."""
    brdf = models.from_spec({"model": "lambert"})
    chunk = 1 << 13
    peaks = []
    for rows in (1 << 15, 1 << 19):
        t = stress.ModelStress("lambert", {})
        stress.check_huge(t, brdf, np.random.default_rng(0), rows, chunk)
        assert t.defects == 0 and t.figures["huge_rows"] == rows
        peaks.append(t.figures["huge_peak_bytes"])
    assert 0 < peaks[1] < 1.5 * peaks[0] + (1 << 20)
    assert peaks[1] <= stress.MEMORY_PER_CHUNK_ROW * chunk < (1 << 19) * 72


def test_quadrature_reference_against_closed_forms():
    from brdf.models.analytic.phong import blinn_phong_normal_albedo

    lam = models.from_spec({"model": "lambert", "albedo": [0.2, 0.5, 1.0]})
    for theta in (0.0, 60.0, 85.0):
        np.testing.assert_allclose(stress.quadrature_albedo(lam, stress._dir(theta, 30.0)), [0.2, 0.5, 1.0],
                                   atol=stress.QUAD_TOL / 2)
    bp = models.from_spec({"model": "blinn-phong", "kd": 0.0, "ks": 1.0, "n": 80.0})
    np.testing.assert_allclose(stress.quadrature_albedo(bp, [0.0, 0.0, 1.0]), blinn_phong_normal_albedo(80.0),
                               rtol=1e-4)


def test_no_looser_than_the_tests():
    """The runtime suite's inputs contain the stress test's, its tolerances are no looser
    than the invariant tests', and it runs at least their samples per view."""
    import model_cases
    import test_invariants
    import test_stress

    ours = stress.adversarial_directions()
    for row in test_stress.DIRS:
        assert any(np.array_equal(row, r, equal_nan=True) for r in ours), row
    assert set(test_stress.U_EDGES.tolist()) <= set(stress.U_EDGES.tolist())
    assert stress.QUAD_TOL <= test_invariants.QUAD_TOL
    assert stress.SAMPLE_RTOL <= 1e-7 and stress.RECIPROCITY_RTOL <= 1e-9
    for name, rtol in model_cases.RECIPROCITY_RTOL.items():
        assert stress.RECIPROCITY_RTOL_BY_MODEL.get(name, stress.RECIPROCITY_RTOL) <= rtol
    assert {t for t, _ in stress.VIEWS} >= set(model_cases.THETA_O_DEG)
    assert stress.PAIRS >= 20_000 and stress.ALBEDO_SAMPLES >= 1 << 16


@pytest.mark.timeout(900)
def test_whole_registry_default_report_is_clean():
    """The default run: every registered model at its parameter corners and every
    representation; no defect, and every registered model stressed at least once."""
    report = stress.run_stress()
    stressed = {m.spec["model"] for m in report.models}
    assert {m["model"] for m in models.list_models()} <= stressed, report.skipped
    clean = [m for m in report.models if m.spec["model"] not in KNOWN_DEFECTS]
    assert sum(m.defects for m in clean) == 0, report.to_markdown()


#: models with defects the stress run finds and that are not fixed yet (each has a strict
#: xfail below, so that a fix shows as an unexpected pass)
KNOWN_DEFECTS = {"rgl"}


@pytest.mark.xfail(strict=True, reason="issue #20: the RGL reader answers non-finite values and sample pdfs "
                                       "or weights that disagree with pdf() / eval on stress inputs")
@pytest.mark.timeout(600)
def test_rgl_stress_is_clean():
    specs = [(name, spec) for name, spec in stress.default_specs() if spec["model"] == "rgl"]
    assert specs
    report = stress.run_stress([s for _, s in specs], names=[n for n, _ in specs])
    assert report.defects == 0, report.to_markdown()
