"""The chooser (brdf.tabulate.choose): what it chooses is within budget on fresh pairs, it
falls back to the exact source when nothing else can be shown within budget, its upper
bound covers E as often as it claims, and its choices are stored and read back."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from brdf import models
from brdf.tabulate import choose, metrics

SMOOTH = {"model": "microfacet", "distribution": "ggx", "alpha": 0.5, "ior": "Cu"}
SHARP = {"model": "microfacet", "distribution": "ggx", "alpha": 0.05, "ior": "Cu"}
#: small pair counts keep the tests short; the contract (an upper bound) holds for any count
PAIRS = 1 << 16
FRESH_PAIRS = 1 << 20
FRESH_SEED = 987_654


def catalog_spec(material_id: str) -> dict:
    text = resources.files("brdf.service").joinpath("data/catalog.json").read_text(encoding="utf-8")
    return next(e["spec"] for e in json.loads(text)["materials"] if e["id"] == material_id)


MERL = catalog_spec("merl-gold-metallic-paint")


@pytest.fixture(autouse=True)
def choices(tmp_path):
    """Every choice of a test in a folder of its own, nothing remembered from another test."""
    folder = tmp_path / "choices"
    choose.set_default_cache_dir(folder)
    choose.forget_memory()
    yield folder
    choose.set_default_cache_dir(None)
    choose.forget_memory()


def auto(source, max_error, optimize="eval", consider=("table", "exact"), pairs=PAIRS) -> dict:
    return {"model": "auto", "source": source, "max_error": max_error, "optimize": optimize,
            "consider": list(consider), "pairs": pairs}


@pytest.mark.parametrize("source, max_error, optimize", [
    (SMOOTH, 0.02, "eval"), (SMOOTH, 0.004, "sample"), (SHARP, 0.05, "eval"), (SHARP, 0.015, "sample"),
    (MERL, 0.01, "memory"), (MERL, 0.003, "eval"),
])
def test_the_choice_is_within_budget_on_fresh_pairs(source, max_error, optimize):
    brdf = models.from_spec(auto(source, max_error, optimize))
    d = choose.describe(brdf)
    reference = models.from_spec(source)
    fresh = metrics.projected_rmse(brdf, reference, n=FRESH_PAIRS, seed=FRESH_SEED)
    assert fresh <= max_error, d
    assert d["error"] <= d["error_upper"] <= max_error
    # the stated E is the project's metric on the chooser's own pairs
    assert d["error"] == pytest.approx(metrics.projected_rmse(brdf, reference, n=PAIRS, seed=choose.MEASURE_SEED),
                                       rel=1e-9, abs=1e-12)
    assert d["confidence"] == 0.95 and d["max_error"] == max_error and d["optimize"] == optimize


@pytest.mark.parametrize("source, optimize", [(SMOOTH, "eval"), (MERL, "memory")])
def test_nothing_cheaper_than_the_choice_was_within_budget(source, optimize):
    """Every candidate cheaper than the choice (as fast, fewer bytes) was measured over
    budget, and the chosen table's bytes are those of its lookup arrays once evaluated."""
    max_error = 0.005
    brdf = models.from_spec(auto(source, max_error, optimize))
    d = choose.describe(brdf)
    assert d["representation"] == "table"
    rate = d["rate_M_per_s"]["eval"] if optimize == "eval" else 0.0
    cheaper = [c for c in d["considered"]
               if c["bytes"] is not None and c["bytes"] < d["bytes"] and c["rate_M_per_s"]["eval"] >= rate]
    assert cheaper and all(c["status"] in ("over budget", "failed") for c in cheaper), d["considered"]
    assert all(c["error_upper"] > max_error for c in cheaper if c["status"] == "over budget")
    wi, wo = metrics.random_pairs(4, seed=1)
    brdf.eval(wi, wo)
    assert d["bytes"] == brdf.values.nbytes + brdf.interpolation_values().nbytes * (d["interpolation"] == "linear")


def test_an_impossible_budget_falls_back_to_the_exact_source_and_says_so():
    brdf = models.from_spec(auto(SHARP, 1e-6))
    d = choose.describe(brdf)
    assert d["representation"] == "exact" and d["fallback"]
    assert "no representation was shown within the budget" in d["note"]
    kinds = [c["kind"] for c in d["considered"]]
    before, after = d["considered"][:kinds.index("exact")], d["considered"][kinds.index("exact") + 1:]
    assert len(before) >= 5 and all(c["status"] == "over budget" for c in before)
    assert all(c["status"].startswith("not measured") for c in after)  # slower than the source
    wi, wo = metrics.random_pairs(1000, seed=3)
    assert np.array_equal(brdf.eval(wi, wo), models.from_spec(SHARP).eval(wi, wo))


def test_an_exact_source_cheaper_than_any_table_is_chosen_as_it_is():
    """Lambert's eval (275 M/s in the benchmark) beats every table's: nothing is baked."""
    d = choose.describe(models.from_spec(auto({"model": "lambert", "albedo": 0.5}, 0.1)))
    assert d["representation"] == "exact"
    assert all(c["status"].startswith("not measured") for c in d["considered"] if c["kind"] != "exact")


def test_the_upper_bound_covers_e_about_as_often_as_stated():
    """Over 40 independent small measurements of one table, the 95 % upper bound is below
    the table's E (measured on 2^21 other pairs) in few of them; a bound that ignored its
    error (the point estimate) would miss about half the time."""
    source = models.from_spec(SMOOTH)
    table = models.from_spec({"model": "table", "source": SMOOTH, "shape": [16, 16, 32]})
    truth = metrics.projected_rmse(table, source, n=1 << 21, seed=5)
    misses = point_misses = 0
    for seed in range(100, 140):
        e, upper = choose.measure(table, choose.Reference(source, 4096, seed=seed))
        misses += upper < truth
        point_misses += e < truth
    assert misses <= 6
    assert point_misses >= 10  # the test can tell a bound from a point estimate


def test_a_second_resolution_builds_only_the_chosen_and_measures_nothing(monkeypatch, choices):
    spec = auto(SMOOTH, 0.003)
    builds, measures = [], []
    real_build, real_measure = choose.build, choose.measure
    monkeypatch.setattr(choose, "build", lambda s: builds.append(s) or real_build(s))
    monkeypatch.setattr(choose, "measure", lambda b, r: measures.append(1) or real_measure(b, r))
    first = choose.describe(models.from_spec(spec))
    assert len(measures) >= 2 and not first["cached"]
    assert len(list(choices.glob("*.json"))) == 1
    for forget in (False, True):  # from memory, then from the file only
        if forget:
            choose.forget_memory()
        builds.clear(), measures.clear()
        again = choose.describe(models.from_spec(spec))
        assert measures == [] and again["cached"]
        assert builds == [first["spec"]]
        assert {k: v for k, v in again.items() if k != "cached"} == {k: v for k, v in first.items() if k != "cached"}
    # another budget is another choice
    builds.clear(), measures.clear()
    other = choose.describe(models.from_spec(auto(SMOOTH, 0.05)))
    assert measures and not other["cached"] and other["bytes"] < first["bytes"]


@pytest.mark.parametrize("garbage", [b"", b"{not json", b"\xff\xfe", b'{"key": "another"}', b"[1, 2]"])
def test_a_corrupted_stored_choice_is_ignored_and_replaced(choices, garbage):
    spec = auto(SMOOTH, 0.02)
    choose.choose(spec)
    (path,) = choices.glob("*.json")
    path.write_bytes(garbage)
    choose.forget_memory()
    record = choose.choose(spec)
    assert not record["cached"] and record["chosen"]["kind"] == "table"
    assert json.loads(path.read_text())["chosen"] == record["chosen"]


def test_an_explicit_cache_dir_is_used(tmp_path, choices):
    folder = tmp_path / "elsewhere"
    choose.resolve(auto(SMOOTH, 0.02), cache_dir=folder)
    assert len(list(folder.glob("*.json"))) == 1 and not list(choices.glob("*.json"))


@pytest.mark.parametrize("change, message", [
    ({"max_error": 0}, "outside (0, 1)"), ({"max_error": 1}, "outside (0, 1)"),
    ({"max_error": -1}, "outside (0, 1)"), ({"max_error": 1.5}, "outside (0, 1)"),
    ({"max_error": "x"}, "expected a number"), ({"max_error": True}, "expected a number"),
    ({"max_error": float("nan")}, "outside (0, 1)"), ({"max_error": None}, "missing"),
    ({"optimize": "speed"}, "optimize"), ({"source": None}, "source"), ({"consider": ["fast"]}, "consider"),
    ({"pairs": 10}, "pairs"), ({"colour": 1}, "unknown parameter"),
    ({"source": {"model": "auto", "source": SMOOTH, "max_error": 0.1}}, "cannot be the source"),
])
def test_bad_specs_are_value_errors_naming_the_field(change, message):
    spec = {**auto(SMOOTH, 0.01), **change}
    spec = {k: v for k, v in spec.items() if v is not None}
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        models.from_spec(spec)


WARD_PLUS_LAMBERT = {"model": "sum", "terms": [
    {"model": "lambert", "albedo": 0.3},
    {"model": "ward", "rho_d": 0.0, "rho_s": 0.15, "alpha_x": 0.2, "alpha_y": 0.2}]}


@pytest.mark.parametrize("source, max_error", [(WARD_PLUS_LAMBERT, 0.01), (SMOOTH, 0.01)])
def test_every_available_kind_is_considered_and_the_choice_holds(monkeypatch, source, max_error):
    """With every kind installed (adaptive tables, analytic fits when their modules are), the
    choice still holds on fresh pairs: a Ward fit of a Lambert + Ward sum (a model the fit can
    write exactly, and faster than the sum) is chosen; one of GGX is not within budget."""
    monkeypatch.setattr(choose, "FIT_MODELS", ("ward",))  # one quick fit keeps the test short
    monkeypatch.setattr(choose, "FIT_OPTIONS", {"error_pairs": 4096, "starts": 1, "pairs": 8192, "max_nfev": 20})
    brdf = models.from_spec(auto(source, max_error, consider=choose.KINDS))
    d = choose.describe(brdf)
    kinds = {c["kind"] for c in d["considered"]}
    assert kinds == set(choose.available_kinds())
    assert metrics.projected_rmse(brdf, models.from_spec(source), n=FRESH_PAIRS, seed=FRESH_SEED) <= max_error
    if "analytic" in kinds:
        fit = next(c for c in d["considered"] if c["kind"] == "analytic")
        assert fit["status"] in ("within budget", "over budget")
        assert d["representation"] == ("analytic" if source is WARD_PLUS_LAMBERT else "table")
        if source is WARD_PLUS_LAMBERT:
            assert brdf.spec["model"] == "ward"


@pytest.mark.parametrize("args", [
    ["--max-error", "0"], ["--max-error", "1"], ["--max-error", "-1"], ["--max-error", "x"],
    ["--max-error", "0.1", "--optimize", "speed"], ["--max-error", "0.1", "--pairs", "many"],
    ["--max-error", "0.1", "--consider", "fast"],
])
def test_the_command_exits_2_on_bad_input(args, capsys, choices):
    from brdf.service.cli import main

    assert main(["choose", "white-lambert", *args, "--cache-dir", str(choices)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err
    assert not choices.exists()


def test_the_command_prints_the_choice(tmp_path, capsys, choices):
    from brdf.service.cli import main

    spec = tmp_path / "m.json"
    spec.write_text(json.dumps({"id": "smooth", "spec": SMOOTH}))
    args = ["choose", str(spec), "--max-error", "0.02", "--pairs", str(PAIRS), "--consider", "table", "--json"]
    assert main(args) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["representation"] == "table" and d["error_upper"] <= 0.02 and not d["cached"]
    assert main(args) == 0 and json.loads(capsys.readouterr().out)["cached"]
    assert main(["choose", "nosuch-material", "--max-error", "0.1"]) == 2


@pytest.mark.skipif("adaptive" not in choose.available_kinds(), reason="adaptive tables not installed")
def test_an_adaptive_table_is_chosen_for_memory_where_it_is_smaller():
    """Under ``memory``, with a fixed table within budget, the adaptive search runs and its
    smaller grid is chosen; it too holds on fresh pairs."""
    source = {"model": "table", "source": SMOOTH, "shape": [32, 32, 64]}
    max_error = 0.03
    brdf = models.from_spec(auto(source, max_error, "memory", consider=("table", "adaptive")))
    d = choose.describe(brdf)
    fixed = [c for c in d["considered"] if c["kind"] == "table" and c["status"] == "within budget"]
    assert fixed and d["representation"] == "adaptive" and d["bytes"] < min(c["bytes"] for c in fixed)
    assert d["bytes"] == brdf.values.nbytes + int(np.prod(brdf.shape)) * (brdf.channels + 1) * 4
    assert metrics.projected_rmse(brdf, models.from_spec(source), n=FRESH_PAIRS, seed=FRESH_SEED) <= max_error


def test_threads_resolving_one_spec_choose_it_once(monkeypatch):
    import threading

    measures = []
    real_measure = choose.measure
    monkeypatch.setattr(choose, "measure", lambda b, r: measures.append(1) or real_measure(b, r))
    spec = auto(SMOOTH, 0.003)
    records = []
    threads = [threading.Thread(target=lambda: records.append(choose.choose(spec))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert len(records) == 3 and sum(not r["cached"] for r in records) == 1
    assert len(measures) == next(len([c for c in r["considered"] if "error" in c and c["kind"] != "exact"])
                                 for r in records if not r["cached"])
