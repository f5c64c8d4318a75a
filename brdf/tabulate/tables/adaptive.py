"""Adaptive half-angle tables: the resolution of each axis chosen from an error target.

The fixed MERL grid (90 x 90 x 180, sqrt theta_h) is the same for chrome and for felt. An
adaptive table is an ordinary :class:`~brdf.tabulate.tables.table.HalfAngleTable` whose
shape (n_theta_h, n_theta_d, n_phi_d) and theta_h mapping were chosen by a greedy search
for the fewest bytes whose error E (:mod:`brdf.tabulate.metrics`) is within ``max_error``.

Parameters
----------
==============  ===============================================  =====  ============  =========
name            meaning                                          unit   range         default
==============  ===============================================  =====  ============  =========
max_error       target error E of the table against its source   --     (0, 1)        --
pairs           pairs of the confirming E (independent pairs)    --     >= 1          2^20
search_pairs    pairs of the cheaper E used during the search    --     >= 1          2^18
seed            seed of both pair sets (drawn from distinct      --     int           0
                streams, so the confirming pairs are not the
                search's)
min_bins        bins per axis of the first candidate             --     >= 2          8
max_bins        most bins per axis                               --     <= 256        256
growth          factor by which one step grows one axis          --     > 1           1.25
==============  ===============================================  =====  ============  =========

Search
------
Start at ``min_bins`` on every axis, with both theta_h mappings (``sqrt``, MERL's, which
puts bins near the specular peak, and ``linear``). At each step every axis is a candidate
for growing by ``growth`` (at least one bin, at most ``max_bins``), and by ``growth``
squared where one step does not lower E (one step may move a bin edge onto the worse side
of a sharp peak), and the current shape with the other mapping is one more; each
candidate is baked with :func:`brdf.tabulate.tables.bake.centre_values` (one vectorised
evaluation of the source at the bin centres) and its E measured on the search pairs, whose
source values are evaluated once. The candidate with the largest fall of E per added byte
is taken (a change of mapping at the same shape costs no byte, and is taken whenever it
lowers E; when no candidate lowers E, the one with the lowest E is taken, so that the
search cannot stall on noise). Once the search E is within the target, E is measured on
``pairs`` fresh pairs; the table is returned only if that confirmed E is within the target
too, and otherwise the search goes on. A candidate (shape, mapping) is baked at most once.
Growing greedily may leave an axis larger than the final shape needs: once E is confirmed,
axes are shrunk while the search E stays within the target (the smaller table kept only if
its confirmed E is within the target too). If every axis reaches ``max_bins`` first,
:class:`ValueError` names the best E reached.

This is a greedy coordinate search in the spirit of adaptive tabulation of measured BRDFs
(e.g. the per-axis parameterisations compared by Rusinkiewicz 1998, "A New Change of
Variables for Efficient BRDF Representation", and the warped grids of Dupuy and Jakob 2018,
"An Adaptive Parameterization for Efficient Material Acquisition and Rendering"): it does not
claim the optimal grid, only one whose error is measured within the target.

Known limits
------------
theta_d and phi_d are always linear: a warp of theta_d would need another mapping in the
compiled lookup kernels (:mod:`brdf.tabulate.tables.lookup`), the hot path of the service,
and is not offered here (see docs/adaptive-tables.md). Bytes are counted as the stored
table: bins x channels x 4 (float32, as in the EXR file).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .. import metrics
from .bake import _as_brdf, _wavelengths, centre_values, describe_source
from .table import MAPPINGS, HalfAngleTable

#: pairs of the cheaper error measured during the search
SEARCH_PAIRS = 1 << 18
#: largest bins per axis the search may reach
MAX_AXIS_BINS = 256
GROWTH = 1.25
#: second entropy word of the pair streams (search, confirmation), apart from metrics' seeds
_STREAM = 0x41445054


def table_bytes(shape, channels: int) -> int:
    """Bytes of a table as stored: bins x channels x 4 (float32)."""
    return int(np.prod(shape)) * int(channels) * 4


@dataclass
class AdaptiveResult:
    """What the search chose, and how it got there (kept as ``table.adaptive``)."""

    max_error: float
    shape: tuple
    theta_h: str
    theta_d: str
    #: E on ``pairs`` pairs independent of the search's
    error: float
    pairs: int
    seed: int
    bytes: int
    search_pairs: int
    #: every step taken: {"shape", "theta_h", "search_error", "bytes"} (and "confirmed_error"
    #: where the search E was within the target and E was confirmed)
    history: list = field(default_factory=list)
    #: candidate bakes made in all
    bakes: int = 0

    def as_dict(self) -> dict:
        d = asdict(self)
        d["shape"] = list(self.shape)
        return d


def check_target(max_error, label: str = "max_error") -> float:
    """A validated error target: a number in the open interval (0, 1)."""
    if isinstance(max_error, bool) or not isinstance(max_error, (int, float, np.integer, np.floating)):
        raise ValueError(f"{label}: expected a number in (0, 1), got {max_error!r}")
    x = float(max_error)
    if not (0.0 < x < 1.0):  # also NaN
        raise ValueError(f"{label}: {max_error} is outside (0, 1)")
    return x


def _grow(n: int, growth: float, max_bins: int) -> int:
    return min(max_bins, max(n + 1, int(round(n * growth))))


class _Search:
    """The source, its values at the search and confirming pairs, and the bakes so far."""

    def __init__(self, brdf, pairs, search_pairs, seed):
        self.brdf = brdf
        streams = np.random.SeedSequence([int(seed), _STREAM]).spawn(2)
        self.search = self._pairs(search_pairs, streams[0])
        self.confirm_seed = streams[1]
        self.pairs = int(pairs)
        self._confirm = None
        self.errors: dict = {}
        self.bakes = 0

    def _pairs(self, n, seed):
        wi, wo = metrics.random_pairs(int(n), seed=seed)
        return wi, wo, self.brdf.eval(wi, wo)

    def table(self, shape, theta_h) -> HalfAngleTable:
        self.bakes += 1
        return HalfAngleTable(centre_values(self.brdf, shape, theta_h), theta_h=theta_h,
                              interpolation="linear", wavelengths=_wavelengths(self.brdf),
                              source=describe_source(self.brdf))

    def search_error(self, shape, theta_h) -> float:
        key = (tuple(shape), theta_h)
        if key not in self.errors:
            wi, wo, ref = self.search
            self.errors[key] = metrics.projected_rmse_values(self.table(shape, theta_h).eval(wi, wo), ref, wi, wo)
        return self.errors[key]

    def confirmed_error(self, table) -> float:
        if self._confirm is None:
            self._confirm = self._pairs(self.pairs, self.confirm_seed)
        wi, wo, ref = self._confirm
        return metrics.projected_rmse_values(table.eval(wi, wo), ref, wi, wo)


def adaptive_bake(source, max_error: float, pairs: int = 1 << 20, seed: int = 0, min_bins: int = 8,
                  max_bins: int = MAX_AXIS_BINS, search_pairs: int = SEARCH_PAIRS,
                  growth: float = GROWTH) -> HalfAngleTable:
    """The table of ``source`` (a BRDF or spec) with the fewest bytes the search finds whose
    E, measured on ``pairs`` pairs independent of the search's, is within ``max_error``.

    The table's ``adaptive`` attribute is an :class:`AdaptiveResult`; its ``error`` holds
    the confirmed E (with the search's record under ``"adaptive"``), as saved in an EXR.

    Raises
    ------
    ValueError
        ``max_error`` outside (0, 1), bad bin limits, or a target that ``max_bins`` on every
        axis does not reach (the message gives the best E reached).
    """
    target = check_target(max_error)
    min_bins, max_bins = int(min_bins), int(max_bins)
    if not (2 <= min_bins <= max_bins <= MAX_AXIS_BINS):
        raise ValueError(f"bins per axis: need 2 <= min_bins <= max_bins <= {MAX_AXIS_BINS}, "
                         f"got {min_bins} and {max_bins}")
    if int(pairs) < 1 or int(search_pairs) < 1:
        raise ValueError(f"pairs and search_pairs must be positive, got {pairs} and {search_pairs}")
    if not growth > 1.0:
        raise ValueError(f"growth must be > 1, got {growth}")
    brdf = _as_brdf(source)
    s = _Search(brdf, pairs, search_pairs, seed)
    channels = brdf.channels

    shape = (min_bins,) * 3
    theta_h = min(MAPPINGS, key=lambda m: s.search_error(shape, m))
    e = s.search_error(shape, theta_h)
    history = [{"shape": list(shape), "theta_h": theta_h, "search_error": e,
                "bytes": table_bytes(shape, channels)}]
    best_confirmed = math.inf
    while True:
        if e <= target:
            table = s.table(shape, theta_h)
            confirmed = s.confirmed_error(table)
            history[-1]["confirmed_error"] = confirmed
            best_confirmed = min(best_confirmed, confirmed)
            if confirmed <= target:
                table, shape, theta_h, confirmed = _shrink(s, table, shape, theta_h, confirmed, target,
                                                           growth, min_bins, history)
                return _finish(table, brdf, target, shape, theta_h, confirmed, s, history, seed)
        candidates = []
        nbytes = table_bytes(shape, channels)
        for axis in range(3):
            # one step, and two where one does not lower E: a single step may move a bin
            # edge onto the worse side of a sharp peak
            for grown_n in (_grow(shape[axis], growth, max_bins), _grow(shape[axis], growth * growth, max_bins)):
                if grown_n <= shape[axis] or (candidates and candidates[-1][2][axis] >= grown_n):
                    break
                grown = tuple(grown_n if a == axis else shape[a] for a in range(3))
                e2 = s.search_error(grown, theta_h)
                candidates.append(((e - e2) / (table_bytes(grown, channels) - nbytes), e2, grown, theta_h))
                if e2 < e:
                    break
        for m in MAPPINGS:  # the other mapping at no cost in bytes: taken when it lowers E
            if m != theta_h and s.search_error(shape, m) < e:
                candidates.append((math.inf, s.search_error(shape, m), shape, m))
        if not candidates:
            best = min(best_confirmed, e)
            raise ValueError(
                f"max_error {target:g} not reached: {max_bins} bins on every axis reach E = {best:.5g} "
                f"(best found; {'confirmed' if best == best_confirmed else 'search'} pairs)")
        gain = [c for c in candidates if c[0] > 0]
        pick = max(gain, key=lambda c: c[0]) if gain else min(candidates, key=lambda c: c[1])
        _, e, shape, theta_h = pick
        history.append({"shape": list(shape), "theta_h": theta_h, "search_error": e,
                        "bytes": table_bytes(shape, channels)})


def _shrink(s, table, shape, theta_h, confirmed, target, growth, min_bins, history):
    """Greedy growth may have grown an axis that a later step made unnecessary: shrink
    axes (largest saving first) while the search E stays within the target, and keep the
    result only if its confirmed E is within the target too (else the confirmed table)."""
    channels = table.channels
    cur = shape
    while True:
        options = []
        for axis in range(3):
            n = max(min_bins, int(round(cur[axis] / growth)))
            if n >= cur[axis]:
                continue
            smaller = tuple(n if a == axis else cur[a] for a in range(3))
            if s.search_error(smaller, theta_h) <= target:
                options.append((table_bytes(smaller, channels), smaller))
        if not options:
            break
        cur = min(options)[1]
    if cur == tuple(shape):
        return table, shape, theta_h, confirmed
    smaller_table = s.table(cur, theta_h)
    e = s.confirmed_error(smaller_table)
    history.append({"shape": list(cur), "theta_h": theta_h, "search_error": s.search_error(cur, theta_h),
                    "bytes": table_bytes(cur, channels), "confirmed_error": e, "shrunk": True})
    if e <= target:
        return smaller_table, cur, theta_h, e
    return table, shape, theta_h, confirmed


def _finish(table, brdf, target, shape, theta_h, confirmed, s, history, seed) -> HalfAngleTable:
    result = AdaptiveResult(max_error=target, shape=tuple(shape), theta_h=theta_h, theta_d="linear",
                            error=confirmed, pairs=s.pairs, seed=int(seed),
                            bytes=table_bytes(shape, table.channels), search_pairs=len(s.search[0]),
                            history=history, bakes=s.bakes)
    table.adaptive = result
    table.error = {
        "metric": metrics.METRIC_NAME,
        "interpolation": "linear",
        "pairs": s.pairs,
        "seed": int(seed),
        "value": confirmed,
        # the file records what was asked and found (the step history stays in memory)
        "adaptive": {"max_error": target, "search_pairs": result.search_pairs, "steps": len(history),
                     "bakes": s.bakes, "theta_d": "linear",
                     # the pairs: metrics.random_pairs(pairs, seed=this stream)
                     "pair_stream": f"SeedSequence([{int(seed)}, {_STREAM}]).spawn(2)[1]"},
    }
    table.spec = {"model": "table", "source": describe_source(brdf), "max_error": target}
    return table
