"""Imports point one way: brdf.service -> brdf.tabulate -> brdf.models, and the client
(brdf_client) imports none of them.

Checked twice: statically, over every import statement of every source file (function-level
and conditional ones included, relative imports resolved against the file's package), and
at run time, in a fresh interpreter that imports a layer, builds every case of every
analytic model (tests/model_cases.py) from its spec, uses it, and then lists what
``sys.modules`` holds.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CLIENT = ROOT / "clients" / "python"

#: layer -> (its source folder, the package it is imported as, module prefixes it must not import)
LAYERS = {
    "brdf.models": (ROOT / "brdf" / "models", "brdf.models", ("brdf.tabulate", "brdf.service")),
    "brdf.tabulate": (ROOT / "brdf" / "tabulate", "brdf.tabulate", ("brdf.service",)),
    "brdf_client": (CLIENT / "brdf_client", "brdf_client", ("brdf",)),
}
#: the top-level names the packages had before they became one namespace
OLD_TOP_LEVEL = ("models", "tabulate", "service")


def _is_under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def imported_modules(path: Path, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file, at any depth.

    ``from X import a`` yields X and X.a (a may be a submodule); relative imports are
    resolved against the file's own package, as the interpreter does.
    """
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module
            out.append((node.lineno, target))
            out += [(node.lineno, f"{target}.{alias.name}") for alias in node.names if alias.name != "*"]
    return sorted(out)


def layer_violations(folder: Path, package: str, forbidden: tuple[str, ...]) -> list[str]:
    found = []
    for path in sorted(folder.rglob("*.py")):
        rel = path.relative_to(folder).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        module = ".".join((package, *parts))
        for line, name in imported_modules(path, module, rel.name == "__init__"):
            bad = [p for p in forbidden if _is_under(name, p)]
            if package.startswith("brdf."):
                bad += [p for p in OLD_TOP_LEVEL if _is_under(name, p)]
            if bad:
                found.append(f"{path.relative_to(folder.parent)}:{line}: imports {name}")
    return found


@pytest.mark.parametrize("layer", list(LAYERS))
def test_no_import_statement_points_the_wrong_way(layer):
    folder, package, forbidden = LAYERS[layer]
    assert folder.is_dir()
    assert layer_violations(folder, package, forbidden) == []


def test_the_scan_sees_every_kind_of_import(tmp_path):
    """A planted violation of each form is found (so an empty answer means something)."""
    pkg = tmp_path / "models"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from ..tabulate import specs\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text(
        "import numpy\n"
        "def f():\n    import brdf.service.app\n"
        "if True:\n    from brdf import tabulate\n"
        "class C:\n    def m(self):\n        from ... import service\n"
        "from . import b\n"
    )
    found = layer_violations(pkg, "brdf.models", ("brdf.tabulate", "brdf.service"))
    assert [f.split(": ", 1)[1] for f in found] == [
        "imports brdf.tabulate", "imports brdf.tabulate.specs",  # __init__: relative, level 2
        "imports brdf.service.app", "imports brdf.tabulate", "imports brdf.service",
    ]


_RUNTIME = r"""
import json, sys
import numpy as np

layer = sys.argv[1]
if layer == "brdf_client":
    import brdf_client
else:
    import importlib
    importlib.import_module(layer)
    from brdf.models import registry
    sys.path.insert(0, "tests")
    from model_cases import CASES
    rng = np.random.default_rng(0)
    wo = rng.normal(size=(64, 3)); wo[:, 2] = abs(wo[:, 2])
    wi = rng.normal(size=(64, 3)); wi[:, 2] = abs(wi[:, 2])
    specs = [case.spec for name in sorted(registry._MODELS) for case in CASES[name]]
    assert len(specs) >= len(registry._MODELS), "every analytic model has a case"
    for spec in specs:
        brdf = registry.from_spec(spec)
        brdf.eval(wi, wo); brdf.pdf(wi, wo); brdf.eval_pdf(wi, wo)
        brdf.sample(wo, rng.random((64, 3)))
        brdf.albedo(wo[:2], n=256)
print(json.dumps(sorted(sys.modules)))
"""


@pytest.mark.parametrize("layer", ["brdf.models", "brdf.tabulate", "brdf_client"])
def test_no_module_of_a_higher_layer_is_loaded(layer):
    """Importing a layer and using every analytic model loads nothing of a higher layer."""
    out = subprocess.run([sys.executable, "-c", _RUNTIME, layer], capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    loaded = json.loads(out.stdout.splitlines()[-1])
    forbidden = LAYERS[layer][2]
    assert [m for m in loaded if any(_is_under(m, p) for p in forbidden)] == []
    if layer == "brdf.models":
        assert "brdf.models.analytic" in loaded  # the models were indeed built
