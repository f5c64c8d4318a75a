"""Convert reference optical data into the package data read by :mod:`brdf.models.optics`.

Developer tool, never used at run time::

    python tools/convert_optics.py [SHARED]      # SHARED defaults to ../shared

reads ``SHARED/data/ior`` (refractiveindex.info database, YAML) and ``SHARED/data/cie``
(CIE colour-matching functions and D65) and writes

* ``brdf/models/data/ior/<material>.csv`` -- ``wavelength_nm,n,k``, one file per material, with
  ``# key: value`` header lines (material, aliases, kind, source file, reference, licence);
* ``brdf/models/data/cie/cie1931_2deg_cmf.csv`` and ``brdf/models/data/cie/cie_d65_spd.csv``.

Tabulated sets are copied as published (wavelengths converted from um to nm), trimmed to
the samples that cover 300-1000 nm (one bracketing sample kept on each side). Dispersion
formulas (refractiveindex.info ``formula 1``, ``2`` and ``4``) are evaluated on a 1 nm grid
over their published range intersected with 300-1000 nm; linear interpolation of that grid
differs from the formula by < 1e-5 in n.

Requires PyYAML (developer dependency only).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np

try:
    import yaml
except ImportError:  # pragma: no cover - developer tool
    sys.exit("convert_optics.py needs PyYAML: pip install pyyaml")

REPO = Path(__file__).resolve().parent.parent
OUT_IOR = REPO / "brdf" / "models" / "data" / "ior"
OUT_CIE = REPO / "brdf" / "models" / "data" / "cie"

#: wavelength span kept in the package data (nm)
KEEP = (300.0, 1000.0)

# name, aliases, kind, file under data/ior/
MATERIALS = [
    ("Ag", "silver", "metal", "main/Ag/nk/Johnson.yml"),
    ("Al", "aluminium aluminum", "metal", "main/Al/nk/Rakic.yml"),
    ("Au", "gold", "metal", "main/Au/nk/Johnson.yml"),
    ("Cr", "chromium", "metal", "main/Cr/nk/Johnson.yml"),
    ("Cu", "copper", "metal", "main/Cu/nk/Johnson.yml"),
    ("Fe", "iron", "metal", "main/Fe/nk/Johnson.yml"),
    ("Ni", "nickel", "metal", "main/Ni/nk/Johnson.yml"),
    ("Pt", "platinum", "metal", "main/Pt/nk/Rakic-LD.yml"),
    ("Ti", "titanium", "metal", "main/Ti/nk/Johnson.yml"),
    ("W", "tungsten", "metal", "main/W/nk/Weaver.yml"),
    ("N-BK7", "glass BK7", "dielectric", "specs/schott/optical/N-BK7.yml"),
    ("SiO2", "fused-silica silica quartz-glass", "dielectric", "main/SiO2/nk/Malitson.yml"),
    ("H2O", "water", "dielectric", "main/H2O/nk/Hale.yml"),
    ("Al2O3", "sapphire", "dielectric", "main/Al2O3/nk/Malitson.yml"),
    ("C", "diamond", "dielectric", "main/C/nk/Phillip.yml"),
    ("TiO2", "rutile", "dielectric", "main/TiO2/nk/Devore-o.yml"),
    ("Si3N4", "silicon-nitride", "dielectric", "main/Si3N4/nk/Luke.yml"),
    ("Si", "silicon", "semiconductor", "main/Si/nk/Green-2008.yml"),
]


def _table(text: str, ncol: int, where: str) -> np.ndarray:
    rows = [line.split() for line in text.strip().splitlines() if line.strip()]
    a = np.array(rows, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != ncol:
        raise ValueError(f"{where}: expected {ncol} columns, got shape {a.shape}")
    # drop exact duplicate rows (W/Weaver repeats one sample); anything else must increase
    keep = np.r_[True, np.any(a[1:] != a[:-1], axis=1)]
    a = a[keep]
    if np.any(np.diff(a[:, 0]) <= 0):
        raise ValueError(f"{where}: wavelengths do not increase")
    return a


def _formula(kind: str, c: list[float], lam_um: np.ndarray) -> np.ndarray:
    """refractiveindex.info dispersion formulas (wavelength in um), returning n."""
    l2 = lam_um * lam_um
    if kind == "formula 1":  # Sellmeier: n^2 - 1 = C1 + sum C_i l^2 / (l^2 - C_{i+1}^2)
        n2 = 1.0 + c[0] + sum(c[i] * l2 / (l2 - c[i + 1] ** 2) for i in range(1, len(c) - 1, 2))
    elif kind == "formula 2":  # Sellmeier-2: n^2 - 1 = C1 + sum C_i l^2 / (l^2 - C_{i+1})
        n2 = 1.0 + c[0] + sum(c[i] * l2 / (l2 - c[i + 1]) for i in range(1, len(c) - 1, 2))
    elif kind == "formula 4":  # n^2 = C1 + C2 l^C3/(l^2 - C4^C5) + C6 l^C7/(l^2 - C8^C9) + C10 l^C11 + ...
        c = list(c) + [0.0] * (17 - len(c))
        n2 = c[0] + c[1] * lam_um ** c[2] / (l2 - c[3] ** c[4]) + c[5] * lam_um ** c[6] / (l2 - c[7] ** c[8])
        for i in range(9, 17, 2):
            n2 = n2 + c[i] * lam_um ** c[i + 1]
    else:
        raise ValueError(f"unsupported dispersion formula {kind!r}")
    return np.sqrt(n2)


def read_nk(path: Path) -> tuple[np.ndarray, dict]:
    """(M, 3) array of wavelength_nm, n, k and the file's YAML document."""
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    n_part = k_part = None
    grid_from_formula = None
    for entry in doc["DATA"]:
        kind = entry["type"]
        if kind == "tabulated nk":
            n_part = _table(entry["data"], 3, str(path))
        elif kind == "tabulated n":
            n_part = _table(entry["data"], 2, str(path))
        elif kind == "tabulated k":
            k_part = _table(entry["data"], 2, str(path))
        elif kind.startswith("formula"):
            lo, hi = (float(x) * 1e3 for x in str(entry["wavelength_range"]).split())
            lam = np.arange(math.ceil(max(lo, KEEP[0])), math.floor(min(hi, KEEP[1])) + 1, 1.0)
            coeffs = [float(x) for x in str(entry["coefficients"]).split()]
            grid_from_formula = np.column_stack([lam, _formula(kind, coeffs, lam / 1e3)])
        else:
            raise ValueError(f"{path}: unsupported DATA type {kind!r}")
    if grid_from_formula is not None:
        lam, n = grid_from_formula[:, 0], grid_from_formula[:, 1]
        k = np.zeros_like(lam) if k_part is None else np.interp(lam, k_part[:, 0] * 1e3, k_part[:, 1])
        return np.column_stack([lam, n, k]), doc
    if n_part is None:
        raise ValueError(f"{path}: no n data")
    lam = n_part[:, 0] * 1e3
    n = n_part[:, 1]
    k = n_part[:, 2] if n_part.shape[1] == 3 else np.zeros_like(lam)
    # keep the samples covering KEEP, with one bracketing sample on each side
    i0 = max(int(np.searchsorted(lam, KEEP[0], side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(lam, KEEP[1], side="left")) + 1, lam.size)
    return np.column_stack([lam[i0:i1], n[i0:i1], k[i0:i1]]), doc


def _plain(html: str) -> str:
    """The REFERENCES field without HTML markup, on one line."""
    return " ".join(re.sub(r"<[^>]+>", "", html).split())


def _doi(html: str) -> str:
    m = re.search(r"https://doi.org/([^\"]+)", html)
    return f"doi:{m.group(1)}" if m else ""


def write_material(name, aliases, kind, rel, shared: Path) -> dict:
    src = shared / "data" / "ior" / rel
    data, doc = read_nk(src)
    ref = _plain(doc.get("REFERENCES", ""))
    doi = _doi(doc.get("REFERENCES", ""))
    comments = " ".join(str(doc.get("COMMENTS", "")).split())
    header = [
        f"material: {name}",
        f"aliases: {aliases}",
        f"kind: {kind}",
        f"source: refractiveindex.info database, {rel}",
        f"reference: {ref}" + (f" {doi}" if doi and doi not in ref else ""),
        f"comments: {comments}" if comments else None,
        "licence: CC0 1.0 (refractiveindex.info database is in the public domain), see LICENSE-CC0.txt",
        "columns: vacuum wavelength in nm, refractive index n, extinction coefficient k",
    ]
    lines = [f"# {h}" for h in header if h] + ["wavelength_nm,n,k"]
    lines += [f"{lam:.9g},{n:.9g},{k:.9g}" for lam, n, k in data]
    out = OUT_IOR / f"{name}.csv"
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return {"name": name, "rows": len(data), "range": (data[0, 0], data[-1, 0]), "file": out.name}


#: CIE D65 relative spectral power 785-830 nm (CIE S 014-2 / ISO 11664-2, Table 1), used
#: where the reference file stops at 780 nm; the CMFs run to 830 nm.
D65_TAIL = [(785, 63.8434), (790, 64.304), (795, 61.8779), (800, 59.4519), (805, 55.7054),
            (810, 51.959), (815, 54.6998), (820, 57.4406), (825, 58.8765), (830, 60.3125)]


def write_cie(shared: Path) -> None:
    cie = shared / "data" / "cie"
    cmf = np.loadtxt(cie / "cie1931_2deg_cmf.csv", delimiter=",", skiprows=1)
    if cmf.shape[1] != 4 or cmf[0, 0] != 360 or cmf[-1, 0] != 830 or np.any(np.diff(cmf[:, 0]) != 1):
        raise ValueError("cie1931_2deg_cmf.csv: expected 360-830 nm at 1 nm with xbar,ybar,zbar")
    lines = [
        "# CIE 1931 2-degree standard colorimetric observer, colour-matching functions",
        "# source: CIE 018:2019 / ISO/CIE 11664-1:2019, 1 nm, 360-830 nm (CIE standard data)",
        "wavelength_nm,xbar,ybar,zbar",
    ] + [f"{int(r[0])},{r[1]:.6e},{r[2]:.6e},{r[3]:.6e}" for r in cmf]
    (OUT_CIE / "cie1931_2deg_cmf.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")

    d65 = np.loadtxt(cie / "cie_d65_spd.csv", delimiter=",", skiprows=1)
    if d65.shape[1] != 2 or np.any(np.diff(d65[:, 0]) != 5):
        raise ValueError("cie_d65_spd.csv: expected a 5 nm table")
    rows = [(int(a), float(b)) for a, b in d65]
    last = rows[-1][0]
    rows += [r for r in D65_TAIL if r[0] > last]
    lines = [
        "# CIE standard illuminant D65, relative spectral power (S(560 nm) = 100), 5 nm",
        "# source: CIE S 014-2/E:2006 / ISO 11664-2:2007, Table 1 (CIE standard data);",
        f"# {rows[0][0]}-{last} nm as in the reference file, {last + 5}-830 nm added from the same CIE table",
        "wavelength_nm,relative_power",
    ] + [f"{a},{b:g}" for a, b in rows]
    (OUT_CIE / "cie_d65_spd.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shared", nargs="?", default="../shared", help="reference data folder (default ../shared)")
    args = ap.parse_args(argv)
    shared = Path(args.shared)
    if not (shared / "data" / "ior").is_dir():
        ap.error(f"{shared}: no data/ior folder")
    OUT_IOR.mkdir(parents=True, exist_ok=True)
    OUT_CIE.mkdir(parents=True, exist_ok=True)
    for name, aliases, kind, rel in MATERIALS:
        info = write_material(name, aliases, kind, rel, shared)
        print(f"{info['file']:12s} {info['rows']:4d} rows  {info['range'][0]:g}-{info['range'][1]:g} nm")
    # brdf/models/data/ior/LICENSE-CC0.txt holds the database's notice and the CC0 1.0 legal code
    notice = (shared / "data" / "ior" / "LICENSE-CC0.txt").read_text(encoding="utf-8").strip()
    ours = OUT_IOR / "LICENSE-CC0.txt"
    if not ours.exists() or notice not in ours.read_text(encoding="utf-8"):
        print(f"warning: {ours} lacks the database's licence notice; add it above the CC0 legal code")
    write_cie(shared)
    print("cie1931_2deg_cmf.csv, cie_d65_spd.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
