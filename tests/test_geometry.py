"""The plane-geometry helpers the LRCG's channels and CDPS's optional points are built from."""
from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from planner.geometry import chords, cross2, segments_cross, segments_cross_many

coords = st.floats(-10.0, 10.0, allow_nan=False)


@given(arrays(float, (6, 2), elements=coords), arrays(float, 6, elements=st.floats(0.05, 5.0)))
def test_each_common_chord_ends_on_both_circles_left_and_right_of_the_centre_line(centres, radii):
    crosses, left, right = chords(centres, radii)
    assert crosses.shape == (5,) and left.shape == right.shape == (5, 2)
    for k in range(5):
        c1, c2, r1, r2 = centres[k], centres[k + 1], radii[k], radii[k + 1]
        d = float(np.hypot(*(c2 - c1)))
        assert crosses[k] == (abs(r1 - r2) < d < r1 + r2)
        if not crosses[k] or min(d, r1 + r2 - d, d - abs(r1 - r2)) < 1e-6:
            continue  # (a chord of nearly touching circles is too short to tell left from right)
        for end in (left[k], right[k]):
            assert abs(np.hypot(*(end - c1)) - r1) < 1e-7 * (1 + d)
            assert abs(np.hypot(*(end - c2)) - r2) < 1e-7 * (1 + d)
        assert cross2(c2 - c1, left[k] - c1) > 0 > cross2(c2 - c1, right[k] - c1)


@given(arrays(float, (8, 4, 2), elements=coords))
def test_segments_cross_exactly_where_both_segments_hold_the_crossing_of_their_lines(pts):
    p1, p2, q1, q2 = pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3]
    many = segments_cross_many(p1, p2, q1, q2)
    for k in range(8):
        u, w = p2[k] - p1[k], q2[k] - q1[k]
        det = float(cross2(u, w))
        if abs(det) < 1e-6 * (1 + np.hypot(*u) * np.hypot(*w)):
            continue  # (nearly) parallel: no single crossing point to locate
        r = q1[k] - p1[k]
        s, t = float(cross2(r, w)) / det, float(cross2(r, u)) / det  # p1 + s u = q1 + t w
        if min(abs(s), abs(1 - s), abs(t), abs(1 - t)) < 1e-6:
            continue  # the crossing is at an end: too close to call
        assert many[k] == (0 < s < 1 and 0 < t < 1)
        assert segments_cross(p1[k], p2[k], q1[k], q2[k]) == many[k]
