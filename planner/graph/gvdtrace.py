"""Tracing a one-pixel-thin skeleton into vertex clusters and pixel chains, compiled with numba.

This is the pixel work of ``gvd._trace`` (what the vertices and edges are is documented there).
It visits only skeleton pixels, in the order the earlier pure-Python tracing did (clusters and
chains numbered in raster order of their first pixel, as ``scipy.ndimage.label`` numbers them;
neighbours in the order of ``OFFSETS``), so the graph is the same one, vertex for vertex and
edge for edge (``tests/test_gvd.py`` compares with that tracing).
"""
from __future__ import annotations

import numba
import numpy as np

#: (row, col) steps to the 8 neighbours, in the order every scan below uses
OFFSETS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


class Trace:
    """What ``trace`` found, as pixel indices into the (unpadded) skeleton, row-major.

    ``cluster_pixel[i]``/``cluster_joint[i]``: vertex i's pixel (its cluster's pixel of largest
    clearance) and whether the cluster holds a pixel of three or more branches;
    ``loop_pixel[j]``: vertex ``len(cluster_pixel) + j``, added on a loop; edge k runs from
    vertex ``edge_a[k]`` over the pixels ``chain[edge_start[k]:edge_end[k]]`` to ``edge_b[k]``.
    """

    def __init__(self, arrays, width: int):
        (self.cluster_pixel, self.cluster_joint, self.loop_pixel, self.edge_a, self.edge_b,
         self.edge_start, self.edge_end, self.chain) = arrays
        self.width = width

    def rows_cols(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.divmod(pixels, self.width)


def trace(skel: np.ndarray, clearance: np.ndarray) -> Trace:
    """Vertex clusters, loop vertices and edge chains of a boolean skeleton."""
    h, w = skel.shape
    if not (skel[0].any() or skel[-1].any() or skel[:, 0].any() or skel[:, -1].any()):
        # the skeleton of a distance field's mask keeps off the image border (the map border
        # is an obstacle ring): every neighbour look-up stays inside, no padded copies needed
        img = np.ascontiguousarray(skel, dtype=bool).view(np.uint8).ravel()  # no copy
        return Trace(_trace(img, np.flatnonzero(img), np.ascontiguousarray(clearance, dtype=float).ravel(), w), w)
    padded = np.zeros((h + 2, w + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = skel
    clear = np.full((h + 2, w + 2), -np.inf)
    clear[1:-1, 1:-1] = clearance
    out = list(_trace(padded.ravel(), np.flatnonzero(padded), clear.ravel(), w + 2))
    # back from padded to unpadded flat indices
    for k in (0, 2, 7):
        r, c = np.divmod(out[k], w + 2)
        out[k] = (r - 1) * w + (c - 1)
    return Trace(out, w)


@numba.njit(cache=True, nogil=True)
def _grow(a, n):
    if n < len(a):
        return a
    b = np.empty(max(2 * len(a), n + 1), dtype=a.dtype)
    b[:len(a)] = a
    return b


@numba.njit(cache=True, nogil=True)
def _bfs(start, label, chain_label, offsets, queue, parent):
    """Breadth-first over the pixels of one chain (``chain_label == label``; a reached pixel
    gets ``-label``); returns how many it reached."""
    queue[0] = start
    parent[0] = -1
    chain_label[start] = -label
    head, tail = 0, 1
    while head < tail:
        p = queue[head]
        for o in offsets:
            q = p + o
            if chain_label[q] == label:
                chain_label[q] = -label
                queue[tail] = q
                parent[tail] = head
                tail += 1
        head += 1
    return tail


@numba.njit(cache=True, nogil=True)
def _path(queue, parent, reached, end):
    """Pixels from the search's start to ``end`` (just ``end`` when the search did not reach it)."""
    pos = -1
    for i in range(reached):
        if queue[i] == end:
            pos = i
            break
    if pos < 0:
        return np.array([end])
    n = 0
    i = pos
    while i >= 0:
        n += 1
        i = parent[i]
    out = np.empty(n, dtype=np.int64)
    i = pos
    for j in range(n - 1, -1, -1):
        out[j] = queue[i]
        i = parent[i]
    return out


@numba.njit(cache=True, nogil=True)
def _trace(img, skel, clear, width):
    n = img.size
    offsets = np.array([-width - 1, -width, -width + 1, -1, 1, width - 1, width, width + 1])
    # skel: the skeleton pixels in raster order; their neighbour counts
    count = np.zeros(len(skel), dtype=np.int64)
    for i in range(len(skel)):
        p = skel[i]
        for o in offsets:
            count[i] += img[p + o]
    # vertex clusters (8-connected), numbered in raster order of their first pixel
    vlabel = np.zeros(n, dtype=np.int32)  # cluster + 1 (-1 until labelled), 0 elsewhere
    for i in range(len(skel)):
        if count[i] != 2:
            vlabel[skel[i]] = -1
    stack = np.empty(len(skel) + 1, dtype=np.int64)
    nv = 0
    for i in range(len(skel)):
        p = skel[i]
        if vlabel[p] == -1:
            nv += 1
            vlabel[p] = nv
            top = 1
            stack[0] = p
            while top:
                top -= 1
                a = stack[top]
                for o in offsets:
                    q = a + o
                    if vlabel[q] == -1:
                        vlabel[q] = nv
                        stack[top] = q
                        top += 1
    best = np.full(nv, -1, dtype=np.int64)
    best_clear = np.full(nv, -np.inf)
    joint = np.zeros(nv, dtype=np.bool_)
    for i in range(len(skel)):
        p = skel[i]
        lab = vlabel[p] - 1
        if lab < 0:
            continue
        if best[lab] < 0 or clear[p] > best_clear[lab]:  # ties: the first in raster order
            best[lab] = p
            best_clear[lab] = clear[p]
        if count[i] >= 3:
            joint[lab] = True
    edge_a = np.empty(64, dtype=np.int64)
    edge_b = np.empty(64, dtype=np.int64)
    edge_s = np.empty(64, dtype=np.int64)
    edge_e = np.empty(64, dtype=np.int64)
    chain = np.empty(max(64, 2 * len(skel)), dtype=np.int64)
    ne = 0
    nc_used = 0
    # vertex clusters that touch directly: an edge with no chain pixels between
    seen = set()
    seen.add(np.int64(-1))
    for i in range(len(skel)):
        p = skel[i]
        a = vlabel[p] - 1
        if a < 0:
            continue
        for o in offsets:
            b = vlabel[p + o] - 1
            if b >= 0 and b != a:
                key = np.int64(min(a, b)) * nv + max(a, b)
                if key not in seen:
                    seen.add(key)
                    edge_a = _grow(edge_a, ne)
                    edge_b = _grow(edge_b, ne)
                    edge_s = _grow(edge_s, ne)
                    edge_e = _grow(edge_e, ne)
                    edge_a[ne], edge_b[ne], edge_s[ne], edge_e[ne] = a, b, nc_used, nc_used
                    ne += 1
    # chains (8-connected runs of two-neighbour pixels), numbered in raster order, with their
    # pixels in raster order (a counting sort of the skeleton list)
    clabel = np.zeros(n, dtype=np.int32)
    ncl = 0
    for i in range(len(skel)):
        p = skel[i]
        if vlabel[p] == 0 and clabel[p] == 0:
            ncl += 1
            clabel[p] = ncl
            top = 1
            stack[0] = p
            while top:
                top -= 1
                a = stack[top]
                for o in offsets:
                    q = a + o
                    if img[q] and vlabel[q] == 0 and clabel[q] == 0:
                        clabel[q] = ncl
                        stack[top] = q
                        top += 1
    first = np.zeros(ncl + 1, dtype=np.int64)
    for i in range(len(skel)):
        lab = clabel[skel[i]]
        if lab:
            first[lab] += 1
    total = 0
    for lab in range(1, ncl + 1):
        size = first[lab]
        first[lab] = total
        total += size
    sizes = np.zeros(ncl + 1, dtype=np.int64)
    members = np.empty(total, dtype=np.int64)
    for i in range(len(skel)):
        lab = clabel[skel[i]]
        if lab:
            members[first[lab] + sizes[lab]] = skel[i]
            sizes[lab] += 1
    queue = np.empty(total + 1, dtype=np.int64)
    parent = np.empty(total + 1, dtype=np.int64)
    loops = np.empty(16, dtype=np.int64)
    nloops = 0
    touch_v = np.empty(16, dtype=np.int64)
    touch_p = np.empty(16, dtype=np.int64)
    for lab in range(1, ncl + 1):
        pix = members[first[lab]:first[lab] + sizes[lab]]
        # which vertex clusters this chain touches, and at which of its pixels (first seen)
        nt = 0
        for p in pix:
            for o in offsets:
                v = vlabel[p + o] - 1
                if v >= 0:
                    known = False
                    for t in range(nt):
                        if touch_v[t] == v:
                            known = True
                            break
                    if not known:
                        touch_v = _grow(touch_v, nt)
                        touch_p = _grow(touch_p, nt)
                        touch_v[nt] = v
                        touch_p[nt] = p
                        nt += 1
        if nt >= 2:
            reached = _bfs(touch_p[0], lab, clabel, offsets, queue, parent)
            for t in range(1, nt):
                path = _path(queue, parent, reached, touch_p[t])
                chain = _grow(chain, nc_used + len(path))
                chain[nc_used:nc_used + len(path)] = path
                edge_a = _grow(edge_a, ne)
                edge_b = _grow(edge_b, ne)
                edge_s = _grow(edge_s, ne)
                edge_e = _grow(edge_e, ne)
                edge_a[ne], edge_b[ne], edge_s[ne], edge_e[ne] = touch_v[0], touch_v[t], nc_used, nc_used + len(path)
                ne += 1
                nc_used += len(path)
            continue
        if nt == 0:  # a closed loop with no vertex: give it one at its first pixel
            p0 = pix[0]
            v = nv + nloops
            loops = _grow(loops, nloops)
            loops[nloops] = p0
            nloops += 1
            clabel[p0] = -lab  # no longer part of the chain
            start = p0
            for o in offsets:
                if clabel[p0 + o] == lab:
                    start = p0 + o
                    break
            if start == p0:
                continue  # nothing left to split
        else:
            v = touch_v[0]
            start = touch_p[0]
        # a chain that leaves vertex v and comes back: split at its middle by a new vertex
        reached = _bfs(start, lab, clabel, offsets, queue, parent)
        if reached < 3:
            continue  # a stub of a pixel or two: noise
        path = _path(queue, parent, reached, queue[reached - 1])
        if len(path) < 3:
            continue
        m = len(path) // 2
        mid = nv + nloops
        loops = _grow(loops, nloops)
        loops[nloops] = path[m]
        nloops += 1
        chain = _grow(chain, nc_used + len(path))
        chain[nc_used:nc_used + len(path)] = path
        edge_a = _grow(edge_a, ne + 1)
        edge_b = _grow(edge_b, ne + 1)
        edge_s = _grow(edge_s, ne + 1)
        edge_e = _grow(edge_e, ne + 1)
        edge_a[ne], edge_b[ne], edge_s[ne], edge_e[ne] = v, mid, nc_used, nc_used + m
        edge_a[ne + 1], edge_b[ne + 1], edge_s[ne + 1], edge_e[ne + 1] = mid, v, nc_used + m + 1, nc_used + len(path)
        ne += 2
        nc_used += len(path)
    return (best, joint, loops[:nloops].copy(), edge_a[:ne].copy(), edge_b[:ne].copy(), edge_s[:ne].copy(),
            edge_e[:ne].copy(), chain[:nc_used].copy())
