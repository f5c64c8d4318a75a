"""Lit spheres of several materials side by side in one PNG (the README's figure).

    python tools/render_spheres.py [SOURCE...] [--out FILE.png] [--size N]

Each SOURCE is what ``brdf render`` takes (a catalog id, a .json material, a table file).
Every sphere is rendered by :func:`brdf.tabulate.render.lit_sphere` with the default lights
and tone-mapped with one exposure for all (:func:`brdf.tabulate.render.auto_exposure` of the
spheres together), so brightness compares fairly; a grey gap of 8 pixels separates them.
Without arguments it remakes docs/images/copper-phong-vs-cook-torrance.png.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from brdf.service.cli import catalog_resolver
from brdf.tabulate import cli, render

cli.register_resolver(catalog_resolver)  # catalog ids as SOURCE, as the `brdf` command takes them

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_SOURCES = ["copper-phong", "copper-cook-torrance"]
DEFAULT_OUT = os.path.join(ROOT, "docs", "images", "copper-phong-vs-cook-torrance.png")
GAP = 8


def side_by_side(images, gap: int = GAP) -> np.ndarray:
    """uint8 RGB of linear ``images`` (same size) in a row, one exposure for all."""
    exposure = render.auto_exposure(np.concatenate(images, axis=1))
    pictures = [render.to_display(im, exposure=exposure) for im in images]
    h = pictures[0].shape[0]
    spacer = np.full((h, gap, 3), 128, dtype=np.uint8)
    row = [pictures[0]]
    for p in pictures[1:]:
        row += [spacer, p]
    return np.concatenate(row, axis=1)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sources", nargs="*", default=DEFAULT_SOURCES, metavar="SOURCE")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="FILE.png")
    parser.add_argument("--size", type=int, default=render.DEFAULT_SIZE, metavar="N")
    args = parser.parse_args(argv)
    images = [render.lit_sphere(render.resolve(s)[1], size=args.size) for s in args.sources]
    render.write_png(args.out, side_by_side(images))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
