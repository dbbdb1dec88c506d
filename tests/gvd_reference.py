"""The pure-Python skeleton tracing the planner used before ``planner.graph.gvdtrace`` (kept as the oracle
that the compiled tracing gives the same graph, vertex for vertex and edge for edge)."""
from __future__ import annotations

from collections import deque

import numpy as np
import scipy.ndimage as ndi

from planner.graph.gvd import JOINT, LOOP, TERMINAL, GvdGraph

EIGHT = np.ones((3, 3), dtype=bool)


def _neighbour_count(skel: np.ndarray) -> np.ndarray:
    return ndi.convolve(skel.astype(np.int8), np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.int8), mode="constant")


def trace_reference(skel: np.ndarray, field_) -> GvdGraph:
    count = _neighbour_count(skel)
    # a pixel with three or more skeleton neighbours; false joints on staircase corners end up
    # with two edges and are merged away by the pruning
    joint = skel & (count >= 3)
    terminal = skel & (count == 1)
    isolated = skel & (count == 0)
    vertex_mask = joint | terminal | isolated
    vlabels, nv = ndi.label(vertex_mask, structure=EIGHT)
    graph = GvdGraph()
    clearance = field_.clearance
    # one vertex per cluster, placed at its pixel of largest clearance
    vr, vc = np.nonzero(vertex_mask)
    if nv:
        lab = vlabels[vr, vc]
        order = np.lexsort((-clearance[vr, vc], lab))  # by label, best clearance first
        first = order[np.r_[True, lab[order][1:] != lab[order][:-1]]]
        is_joint = np.zeros(nv + 1, dtype=bool)
        np.logical_or.at(is_joint, lab, joint[vr, vc])
        for i in first:
            graph.add_vertex(field_.pixel_to_xy(vr[i], vc[i]), JOINT if is_joint[lab[i]] else TERMINAL)
    chains = skel & ~vertex_mask
    clabels, nc = ndi.label(chains, structure=EIGHT)
    h, w = skel.shape
    offsets = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]
    # vertex clusters that touch directly: an edge with no chain pixels between
    seen_pairs = set()
    for r, c in zip(vr, vc):
        a = vlabels[r, c] - 1
        for dr, dc in offsets:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and vlabels[rr, cc] and vlabels[rr, cc] - 1 != a:
                b = vlabels[rr, cc] - 1
                if (min(a, b), max(a, b)) not in seen_pairs:
                    seen_pairs.add((min(a, b), max(a, b)))
                    graph.add_edge(a, b, np.stack([graph.points[a], graph.points[b]]))
    if not nc:
        return graph
    slices = ndi.find_objects(clabels)
    for lab, sl in enumerate(slices, start=1):
        r0, c0 = sl[0].start, sl[1].start
        sub = clabels[sl] == lab
        pix = [(r0 + r, c0 + c) for r, c in zip(*np.nonzero(sub))]
        pixset = set(pix)
        # which vertex clusters does this chain touch, and at which of its pixels
        touch: dict[int, tuple[int, int]] = {}
        for r, c in pix:
            for dr, dc in offsets:
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and vlabels[rr, cc]:
                    touch.setdefault(vlabels[rr, cc] - 1, (r, c))
        if not touch:  # a closed loop with no vertex: give it one
            r, c = pix[0]
            v = graph.add_vertex(field_.pixel_to_xy(r, c), LOOP)
            pixset.discard((r, c))
            touch = {v: _neighbour_in(pixset, r, c, offsets)}
            _loop_edges(graph, field_, v, pixset, touch[v], offsets)
            continue
        vids = list(touch)
        if len(vids) == 1:
            _loop_edges(graph, field_, vids[0], pixset, touch[vids[0]], offsets)
            continue
        start = vids[0]
        parent = _bfs(pixset, touch[start], offsets)
        for other in vids[1:]:
            chain = _path_back(parent, touch[other])[::-1]  # from start's pixel to other's
            pts = field_.pixel_to_xy(np.array([p[0] for p in chain]), np.array([p[1] for p in chain]))
            graph.add_edge(start, other, np.vstack([graph.points[start], pts, graph.points[other]]))
    return graph


def _neighbour_in(pixset, r, c, offsets):
    for dr, dc in offsets:
        if (r + dr, c + dc) in pixset:
            return (r + dr, c + dc)
    return (r, c)


def _bfs(pixset, start, offsets) -> dict:
    parent = {start: None}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in offsets:
            q = (r + dr, c + dc)
            if q in pixset and q not in parent:
                parent[q] = (r, c)
                queue.append(q)
    return parent


def _path_back(parent: dict, end) -> list:
    out = []
    node = end
    while node is not None:
        out.append(node)
        node = parent.get(node)
    return out


def _loop_edges(graph: GvdGraph, field_, v: int, pixset, start, offsets) -> None:
    """A chain that leaves vertex v and comes back: split it at its middle by a new vertex."""
    parent = _bfs(pixset, start, offsets)
    if len(parent) < 3:
        return  # a stub of a pixel or two: noise
    far = list(parent)[-1]
    chain = _path_back(parent, far)[::-1]
    if len(chain) < 3:
        return
    m = len(chain) // 2
    mid = graph.add_vertex(field_.pixel_to_xy(*chain[m]), LOOP)
    pts = field_.pixel_to_xy(np.array([p[0] for p in chain]), np.array([p[1] for p in chain]))
    graph.add_edge(v, mid, np.vstack([graph.points[v], pts[: m + 1]]))
    graph.add_edge(mid, v, np.vstack([pts[m:], graph.points[v]]))
