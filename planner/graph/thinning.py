"""Topology-preserving thinning of a free mask to its one-pixel-thin centre lines (the GVD pixels).

The rule is the classic directional parallel thinning (A. Rosenfeld, "A characterization of
parallel thinning algorithms", Information and Control 29, 1975): four sub-iterations, north,
south, east and west, each deleting at once every pixel that is a border pixel on that side
(that neighbour is background), is 8-simple (its 8 neighbours hold exactly one 8-connected run:
deleting it joins or splits nothing) and is not an end point (it has two or more neighbours).
Deleting such pixels of one side in parallel keeps every 8-connected component and every hole
(Rosenfeld's theorem; ``tests/test_gvd.py`` checks it on random masks), and peeling the four
sides in turn keeps the lines in the middle of corridors and round L-bends.

Why not scikit-image: its ``skeletonize`` (and ``thin``) look at every foreground pixel in every
sub-iteration, and a free region h pixels wide takes about h sub-iterations: on a 256 x 256
Moving AI map split into 0.05 m cells (2560 x 2560 pixels) that is several seconds. A pixel's
fate in a sub-iteration depends only on its 8 neighbours and on the sub-iteration's direction,
so each pixel keeps one bit per direction saying whether that direction's sub-iteration
would delete it, and the bits change only when a neighbour is deleted: each sub-iteration
deletes the pixels whose bit is set and looks up the neighbours of those again. That is the
parallel algorithm's result, in time proportional to the area, compiled with numba.

Departure from the earlier planner: the GVD used to be ``skimage.morphology.skeletonize``, a
Zhang-Suen variant whose deletion table is not published as a rule, so it could not be
re-implemented as the same thing. Both keep the topology, and the lines are the same to within
a pixel: on the bundled maps and on den520d at 0.5 m, every pixel of this skeleton is at most
one pixel (0.05 m) from Zhang-Suen's, the mean clearance along it is the same to 1 cm, and the
graphs have the same vertices and edges but for a handful (``python -m planner.bench.prep``).
Guo and Hall's two-sub-iteration rule (``skimage.morphology.thin``) was tried first: it cuts
the inside of L-bends by two cells (scenario 2's 1.4 m corridors measured 1.23 m).
"""
from __future__ import annotations

import numba
import numpy as np

from ..errors import PreparationStopped


def _directional_tables() -> np.ndarray:
    """Deletion table of each sub-iteration (north, south, east, west), indexed by the
    8-neighbour code of a pixel: bit k is neighbour x_(k+1), counter-clockwise from the east
    (x1 = E, x2 = NE, x3 = N, x4 = NW, x5 = W, x6 = SW, x7 = S, x8 = SE)."""
    tables = np.zeros((4, 256), dtype=np.uint8)
    for code in range(256):
        x = [code >> k & 1 for k in range(8)] + [code & 1]  # x[8] is x1 again
        # runs of 8-connected neighbours, counted at their 4-neighbour gaps (Hilditch)
        runs = sum(1 for i in (0, 2, 4, 6) if not x[i] and (x[i + 1] or x[i + 2]))
        if runs != 1 or sum(x[:8]) < 2:
            continue
        east, north, west, south = x[0], x[2], x[4], x[6]
        for table, side in zip(tables, (north, south, east, west)):
            table[code] = side == 0
    return tables


TABLES = _directional_tables()
PERIOD = len(TABLES)
#: bit d of DELETABLE[code]: the sub-iteration of direction d deletes a pixel of that code
DELETABLE = (TABLES.astype(np.uint8) << np.arange(PERIOD, dtype=np.uint8)[:, None]).sum(axis=0).astype(np.uint8)


def thin(mask: np.ndarray, should_stop=None, check_every: int = 32) -> np.ndarray:
    """The skeleton of a boolean mask (same shape, boolean): the directional thinning above.

    ``should_stop()``, if given, is asked every ``check_every`` sub-iterations; a True answer
    raises ``PreparationStopped``.
    """
    mask = np.asarray(mask, dtype=bool)
    h, w = mask.shape
    padded = np.zeros((h + 2, w + 2), dtype=np.uint8)  # a background ring: no border cases
    padded[1:-1, 1:-1] = mask
    img = padded.ravel()
    deletable = np.zeros(img.size, dtype=np.uint8)
    work = _border(img, w + 2, DELETABLE, deletable)
    k = 0
    while len(work):
        work, k = _thin_steps(img, w + 2, DELETABLE, deletable, work, k, check_every)
        if len(work) and should_stop is not None and should_stop():
            raise PreparationStopped("the GVD (thinning)")
    return padded[1:-1, 1:-1].astype(bool)


@numba.njit(cache=True, nogil=True)
def _code(img, p, width):
    return (img[p + 1] | img[p - width + 1] << 1 | img[p - width] << 2 | img[p - width - 1] << 3
            | img[p - 1] << 4 | img[p + width - 1] << 5 | img[p + width] << 6 | img[p + width + 1] << 7)


@numba.njit(cache=True, nogil=True)
def _border(img, width, table, deletable):
    """The pixels some direction would delete now, with those directions marked."""
    n = img.size
    m = 0
    for p in range(width, n - width):
        if img[p]:
            bits = table[_code(img, p, width)]
            if bits:
                deletable[p] = bits
                m += 1
    out = np.empty(m, dtype=np.int64)  # (counted first: a list the size of the image is large)
    m = 0
    for p in range(width, n - width):
        if deletable[p]:
            out[m] = p
            m += 1
    return out


@numba.njit(cache=True, nogil=True)
def _thin_steps(img, width, table, deletable, work, k, budget):
    """Up to ``budget`` sub-iterations from sub-iteration ``k``. ``work`` holds exactly the
    pixels with a ``deletable`` bit (bit d: the sub-iteration of direction d deletes it, given
    its neighbourhood now); returns the work list to go on from (empty: done)."""
    offsets = np.array([-width - 1, -width, -width + 1, -1, 1, width - 1, width, width + 1])
    for _ in range(budget):
        if len(work) == 0:
            break
        bit = np.uint8(1 << (k % PERIOD))
        deleted = np.empty(len(work), dtype=np.int64)
        nd = 0
        for p in work:  # every pixel this direction deletes, on the state at the start ...
            if deletable[p] & bit:
                deleted[nd] = p
                nd += 1
        for i in range(nd):  # ... deleted at once, as the parallel algorithm does
            img[deleted[i]] = 0
            deletable[deleted[i]] = 0
        # only the neighbours of deleted pixels have a new neighbourhood: look them up again
        added = np.empty(8 * nd, dtype=np.int64)
        na = 0
        for i in range(nd):
            p = deleted[i]
            for o in offsets:
                q = p + o
                if img[q]:
                    bits = table[_code(img, q, width)]
                    if bits and deletable[q] == 0:
                        added[na] = q
                        na += 1
                    deletable[q] = bits
        nxt = np.empty(len(work) + na, dtype=np.int64)
        m = 0
        for p in work:
            if deletable[p]:
                nxt[m] = p
                m += 1
        nxt[m:m + na] = added[:na]
        work = nxt[:m + na]
        k += 1
    return work, k
