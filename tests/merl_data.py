"""Full-size MERL files for the table tests, made once per session in a temp dir.

The files are written here from the MERL format description (header, then all R, G, B
as little-endian float64, index phi_d + 180 (theta_d + 90 theta_h), stored = f / scale),
not with the project's writer, from the shipped neural fits of real MERL materials
evaluated at the documented bin centres. Bins whose centre lies below the horizon are
stored as -1 ("not measured"), as in MERL's own files.
"""

from __future__ import annotations

import struct

import numpy as np

from brdf.tabulate.neural.nbrdf import NeuralMERL

SCALES = (1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0)
NH, ND, NP = 90, 90, 180
_made: dict = {}


def centre_angles():
    """Bin-centre angles (nh, nd, np) from the documented convention."""
    i = (np.arange(NH) + 0.5) / NH
    th = i * i * (np.pi / 2)
    td = (np.arange(ND) + 0.5) / ND * (np.pi / 2)
    pd = (np.arange(NP) + 0.5) / NP * np.pi
    return np.meshgrid(th, td, pd, indexing="ij")


def centre_below_horizon(TH, TD, PD):
    """wi, wo of each centre (phi_h = 0) by explicit rotation; True where one has z <= 0."""
    d = np.stack([np.sin(TD) * np.cos(PD), np.sin(TD) * np.sin(PD), np.cos(TD)], -1)
    # wi = R_y(theta_h) d; wo = R_y(theta_h) (-d_x, -d_y, d_z)
    zi = -np.sin(TH) * d[..., 0] + np.cos(TH) * d[..., 2]
    zo = np.sin(TH) * d[..., 0] + np.cos(TH) * d[..., 2]
    return (zi <= 0) | (zo <= 0)


def merl_file(tmp_path_factory, material: str) -> str:
    """Path of a 90x90x180 MERL file of ``material`` (made once per session)."""
    if material in _made:
        return _made[material]
    TH, TD, PD = centre_angles()
    f = NeuralMERL(material).eval_angles(TH, TD, PD).reshape(NH, ND, NP, 3)
    below = centre_below_horizon(TH, TD, PD)
    path = tmp_path_factory.getbasetemp() / f"{material}.binary"
    with open(path, "wb") as out:
        out.write(struct.pack("<3i", NH, ND, NP))
        for c in range(3):
            stored = f[..., c] / SCALES[c]
            stored[below] = -1.0
            out.write(stored.astype("<f8").tobytes())
    _made[material] = str(path)
    return str(path)
