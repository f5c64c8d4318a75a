"""Optional compiled packing of request rows, used when numba is installed
(``pip install brdf-client[fast]``).

numpy packs a 65,536-pair batch of float64 directions in about 0.8 ms: its cast runs one
short inner loop per row of 3, and interleaving the two sides is a second pass. One
compiled loop over the rows does both in about 0.26 ms (measured on the same machine),
which is a third of the client's work per request. The rows are bit for bit what numpy
writes (the same round-to-nearest cast); without numba, or for other dtypes, numpy packs.
"""

from __future__ import annotations

import numpy as np

#: rows from which packing is compiled (below, numpy is as fast and numba stays unloaded)
MIN_ROWS = 4096
#: dtypes the compiled loop takes
DTYPES = (np.dtype(np.float64), np.dtype(np.float32))

_kernel = None
_tried = False


def packer():
    """The compiled ``pack(a, b, start, stop, out)``, or None without numba."""
    global _kernel, _tried
    if not _tried:
        _tried = True
        try:
            import numba
        except ImportError:
            return None

        @numba.njit(cache=True, nogil=True)
        def pack(a, b, start, stop, out):
            sa = 0 if a.shape[0] == 1 else 1  # a one-row side broadcasts
            sb = 0 if b.shape[0] == 1 else 1
            for q in range(stop - start):
                ra = (start + q) * sa
                rb = (start + q) * sb
                for k in range(3):
                    out[q, k] = a[ra, k]
                    out[q, 3 + k] = b[rb, k]

        _kernel = pack
    return _kernel


def pack_into(a: np.ndarray, b: np.ndarray, start: int, stop: int, out: np.ndarray) -> bool:
    """Rows ``start:stop`` of the two sides into ``out`` (n, 6) float32 when the compiled
    loop applies (numba present, enough rows, float64 or float32 sides); False otherwise."""
    if stop - start < MIN_ROWS or a.dtype not in DTYPES or b.dtype not in DTYPES or not out.dtype.isnative:
        return False
    kernel = packer()
    if kernel is None:
        return False
    kernel(a, b, start, stop, out)
    return True
