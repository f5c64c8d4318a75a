"""Benchmarks of the product's hot paths, run as ``python -m bench [--quick]``.

Each section is a module that registers one function with :func:`section`; the function
takes a :class:`Context` and returns markdown (a heading-less body: tables and notes).
``python -m bench`` runs every registered section (or those named with ``--sections``),
prints the report and writes it to ``docs/benchmarks.md`` (atomically). Adding a section
(tables, sampling, service, neural) is adding a module here and its name to
``SECTION_MODULES``.

Benchmarks are not tests: nothing here asserts; targets are reported as met or missed.
"""

from __future__ import annotations

from dataclasses import dataclass

# idle numba / BLAS threads sleep instead of spinning (before numpy loads), so that one
# measurement's leftover spinning does not slow the next, nor a server under test
from brdf.service.tuning import quiet_idle_threads

quiet_idle_threads()
from typing import Callable


@dataclass(frozen=True)
class Context:
    """What every section may use: problem size, repeats and the seed."""

    n: int = 1_000_000
    repeats: int = 3
    quick: bool = False
    seed: int = 2024
    threads: int = 1


@dataclass(frozen=True)
class Section:
    name: str
    title: str
    run: Callable[[Context], str]


SECTIONS: dict[str, Section] = {}


def section(name: str, title: str):
    """Decorator: register ``fn(ctx) -> markdown`` as the benchmark section ``name``."""

    def deco(fn):
        if name in SECTIONS:
            raise ValueError(f"benchmark section {name!r} registered twice")
        SECTIONS[name] = Section(name, title, fn)
        return fn

    return deco


#: section modules in report order; a listed module that does not exist yet is skipped
SECTION_MODULES = ("models", "tables", "sampling", "neural", "service", "tradeoff", "choose", "anisotropic")


def load_sections() -> dict[str, Section]:
    """Import the section modules (each registers itself) and return the registry."""
    import importlib
    import importlib.util

    for mod in SECTION_MODULES:
        if importlib.util.find_spec(f"{__name__}.{mod}") is not None:
            importlib.import_module(f"{__name__}.{mod}")
    return SECTIONS
