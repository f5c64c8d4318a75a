"""Every analytic model's module docstring has a parameter table (name, meaning, unit,
range, default; the format of brdf/models/analytic/microfacet.py) that lists exactly the
model's ``params``, with the same unit, range and default: the table is documentation of
the definitions the registry validates against, and this test keeps both in step.

Table conventions: an RST simple table whose header is ``name meaning unit range
default``; a name cell may list several parameters that share a row (``eta, k``); unit
``--`` is dimensionless; a numeric range is ``[lo, hi]`` (numbers, or ``pi``, ``pi/2``);
a choice lists its options as ``a|b`` or refers to a list elsewhere in the docstring
(``see above``), as a free-text parameter may (``see optics``); a default is a number, a
list ``[...]``, a word or ``"text"``, optionally followed by a note in parentheses
(``0.5 (color)``), and ``--`` or a note alone (``(*)``) when there is none. A module with
several models either has one table for all or one per model, under a heading that names
the models in double backquotes.
"""

from __future__ import annotations

import inspect
import math
import re

import pytest

from brdf.models import registry

_BORDER = re.compile(r"^\s*=+(\s+=+)+\s*$")
_HEADER = ["name", "meaning", "unit", "range", "default"]


def _analytic_models():
    return {name: cls for name, cls in sorted(registry._MODELS.items())
            if cls.__module__.startswith("brdf.models.analytic.")}


def _spans(border: str):
    return [(m.start(), m.end()) for m in re.finditer(r"=+", border)]


def _cells(line: str, spans):
    cells = []
    for k, (a, b) in enumerate(spans):
        end = len(line) if k == len(spans) - 1 else spans[k + 1][0]
        cells.append(line[a:end].strip())
    return cells


def parameter_tables(doc: str):
    """[(heading or '', {name: (unit, range, default)})] of the parameter tables in ``doc``."""
    lines = doc.splitlines()
    tables = []
    i = 0
    while i < len(lines):
        if _BORDER.match(lines[i]) and i + 2 < len(lines) and _BORDER.match(lines[i + 2]):
            spans = _spans(lines[i])
            header = [c.lower() for c in _cells(lines[i + 1], spans)]
            j = i + 3
            rows = []
            while j < len(lines) and not _BORDER.match(lines[j]):
                rows.append(_cells(lines[j], spans))
                j += 1
            if header == _HEADER:
                k = i - 1
                while k >= 0 and (not lines[k].strip() or set(lines[k].strip()) <= set("-=")):
                    k -= 1
                heading = lines[k] if k >= 0 else ""
                entries = {}
                for name, _meaning, unit, rng, default in rows:
                    if not name:  # a continuation line of the row above
                        continue
                    for n in name.split(","):
                        entries[n.strip()] = (unit, rng, default)
                tables.append((heading, entries))
            i = j + 1
        else:
            i += 1
    return tables


def _table_of(name: str, doc: str):
    tables = parameter_tables(doc)
    named = [t for h, t in tables if f"``{name}``" in h]
    if named:
        assert len(named) == 1, f"{name}: {len(named)} parameter tables name it"
        return named[0]
    unnamed = [t for h, t in tables if "``" not in h]
    assert len(unnamed) == 1, f"{name}: expected one parameter table in its module docstring, found {len(tables)}"
    return unnamed[0]


def _number(text: str) -> float:
    t = text.strip().replace(" ", "")
    m = re.fullmatch(r"(-?)pi(?:/(\d+))?", t)
    if m:
        return (-1 if m.group(1) else 1) * math.pi / (int(m.group(2)) if m.group(2) else 1)
    return float(t)


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0)


def _check_range(label, p, cell):
    if p.kind in ("float", "color", "floats"):
        m = re.fullmatch(r"\[([^,\]]+),([^\]]+)\]", cell.replace(" ", ""))
        assert m, f"{label}: range {cell!r} is not [lo, hi]"
        lo, hi = _number(m.group(1)), _number(m.group(2))
        assert _same(lo, p.lo) and _same(hi, p.hi), f"{label}: range {cell!r}, defined [{p.lo}, {p.hi}]"
    elif p.kind == "choice":
        if cell.startswith("see "):
            return
        assert cell.split("|") == list(p.choices), f"{label}: range {cell!r}, choices {list(p.choices)}"
    else:
        assert cell == "--" or cell.startswith("see "), f"{label}: range {cell!r} for a {p.kind} parameter"


def _check_default(label, p, cell):
    value = re.sub(r"\s*\(.*\)\s*$", "", cell).strip()  # a trailing note in parentheses
    if p.default is None:
        assert value in ("", "--"), f"{label}: default {cell!r}, defined none"
        return
    assert value not in ("", "--"), f"{label}: default {cell!r}, defined {p.default!r}"
    if isinstance(p.default, (list, tuple)):
        got = [_number(x) for x in value.strip("[]").split(",")]
        assert len(got) == len(p.default) and all(_same(a, b) for a, b in zip(got, p.default)), \
            f"{label}: default {cell!r}, defined {p.default!r}"
    elif isinstance(p.default, str):
        assert value.strip('"') == p.default, f"{label}: default {cell!r}, defined {p.default!r}"
    else:
        assert _same(_number(value), float(p.default)), f"{label}: default {cell!r}, defined {p.default!r}"


MODELS = _analytic_models()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_parameter_table_matches_the_definitions(name):
    cls = MODELS[name]
    doc = inspect.getmodule(cls).__doc__ or ""
    table = _table_of(name, doc)
    defined = {p.name: p for p in cls.params}
    assert set(table) == set(defined), f"{name}: table lists {sorted(table)}, defined {sorted(defined)}"
    for pname, p in defined.items():
        unit, rng, default = table[pname]
        label = f"{name}.{pname}"
        assert (unit in ("", "--") and p.unit == "") or unit == p.unit, f"{label}: unit {unit!r}, defined {p.unit!r}"
        _check_range(label, p, rng)
        _check_default(label, p, default)


def test_every_analytic_model_is_checked():
    """The analytic families register on import; the test must see them all."""
    assert {"lambert", "phong", "phong-normalized", "blinn-phong", "ward", "ashikhmin-shirley",
            "oren-nayar"} <= set(MODELS)


def test_the_table_reader_reads_a_known_table():
    doc = """Title

    Parameters of ``m``
    -------------------
    =====  =======  ====  ========  ===========
    name   meaning  unit  range     default
    =====  =======  ====  ========  ===========
    a      first    rad   [0, pi/2] 0.3
    b, c   shared   --    [1e-4, 1] 0.5 (color)
    =====  =======  ====  ========  ===========
    """
    (heading, table), = parameter_tables(doc)
    assert "``m``" in heading
    assert table == {"a": ("rad", "[0, pi/2]", "0.3"), "b": ("--", "[1e-4, 1]", "0.5 (color)"),
                     "c": ("--", "[1e-4, 1]", "0.5 (color)")}
