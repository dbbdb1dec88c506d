"""The prioritised fallback: who a UAV that found no path is moved in front of, and the start slack per round."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from planner.search.prioritised import promoted
from planner.solution import TimedPath

D_MIN = 0.5


def line(name: str, *points, speed: float = 1.0) -> TimedPath:
    xy = np.array(points, dtype=float)
    t = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T)) / speed])
    return TimedPath(name, t, xy)


def search_that_finds(path):
    """A stand-in for the search: ``plan_against`` answers ``path`` (None: no path)."""
    return SimpleNamespace(d_min=D_MIN, fallback_expansions=100, view=None,
                           plan_against=lambda *a, **k: None if path is None else (None, path))


def test_a_uav_boxed_in_at_its_start_goes_before_the_first_uav_that_passes_through_it():
    boxed = line("boxed", (5.0, 5.0), (9.0, 5.0))
    others = [line("far", (0.0, 0.0), (0.0, 3.0)),            # nowhere near
              line("through", (3.0, 5.1), (8.0, 5.1), (8.0, 9.0)),  # passes through the boxed start
              line("later", (5.0, 2.0), (5.0, 8.0))]          # passes through it too, later in the order
    timed = others + [None]
    node = SimpleNamespace(view=None, constraints=(), timed=others + [boxed])
    order, at = promoted(search_that_finds(None), node, [0, 1, 2, 3], 3, timed)
    assert order == [0, 3, 1, 2] and at == 1  # no goal is on its way: passing through it decides


def test_a_uav_blocked_by_a_parked_uav_goes_before_the_first_that_parks_on_its_way():
    failed_root = line("failed", (0.0, 5.0), (10.0, 5.0))
    free_path = line("failed", (0.0, 5.0), (5.0, 8.0), (10.0, 5.0))  # its way with the arrived UAVs gone
    others = [line("a", (1.0, 0.0), (1.0, 1.0)),
              line("b", (2.0, 0.0), (8.0, 0.5)),
              line("parks-on-the-way", (9.0, 9.0), (5.0, 8.2)),
              line("parks-on-the-straight-line", (9.0, 1.0), (6.0, 5.0))]
    timed = others + [None]
    node = SimpleNamespace(view=None, constraints=(), timed=others + [failed_root])
    order, at = promoted(search_that_finds(free_path), node, [0, 1, 2, 3, 4], 4, timed)
    assert order == [0, 1, 4, 2, 3] and at == 2  # the path it would fly decides, not its old one


def test_a_uav_nobody_is_in_the_way_of_goes_to_the_front():
    failed_root = line("failed", (0.0, 5.0), (10.0, 5.0))
    others = [line("a", (0.0, 0.0), (3.0, 0.0)), line("b", (0.0, 9.0), (3.0, 9.0))]
    node = SimpleNamespace(view=None, constraints=(), timed=others + [failed_root])
    order, at = promoted(search_that_finds(failed_root), node, [0, 1, 2], 2, others + [None])
    assert order == [2, 0, 1] and at == 0


def test_after_rounds_of_promotions_the_uav_in_the_way_is_demoted_behind_the_failed_one():
    failed_root = line("failed", (0.0, 5.0), (10.0, 5.0))
    others = [line("a", (1.0, 0.0), (1.0, 1.0)),
              line("parks-on-the-way", (9.0, 9.0), (5.0, 5.2)),
              line("c", (2.0, 9.0), (3.0, 9.0))]
    node = SimpleNamespace(view=None, constraints=(), timed=others + [failed_root])
    order, at = promoted(search_that_finds(failed_root), node, [0, 1, 2, 3], 3, others + [None], demote=True)
    assert order == [0, 2, 3, 1] and at == 1  # only the UAV in the way changes place: c keeps its path


def test_the_first_round_plans_without_start_slack_and_later_rounds_with_it():
    """Round one: UAVs not planned yet stand at their starts only until their paths leave them;
    once a round has failed, the later rounds add ``START_SLACK_S`` (and the search keeps it)."""
    from planner.search import hcbs, prioritised

    paths = [line("a", (0.0, 0.0), (4.0, 0.0)), line("b", (0.0, 3.0), (4.0, 3.0)), line("c", (0.0, 6.0), (4.0, 6.0))]
    slack_seen: list[tuple[int, float]] = []

    def plan_against(view, i, constraints, others, starting, budget, parked=True, polish=False, lattice=None):
        slack_seen.append((h.stats["fallback_rounds"], h.start_slack_s))
        if h.stats["fallback_rounds"] == 1 and i == 2 and polish:
            return None  # the last UAV fails the first round
        return None, paths[i]

    h = SimpleNamespace(d_min=D_MIN, fallback_expansions=100, fallback_lanes=1, fallback_rounds=5,
                        stats={}, rng=np.random.default_rng(0), start_slack_s=hcbs.START_SLACK_S,
                        check_time=lambda: None, plan_against=plan_against,
                        repair_order=lambda conflicts, timed: list(range(len(timed))),
                        all_conflicts=lambda p, t: {}, conflict_between=lambda i, j, p, t: None)
    node = SimpleNamespace(view=None, constraints=(), timed=paths, paths=[None] * 3, conflicts={})
    found = prioritised.plan_in_order(h, node)
    assert found is not None and h.stats["fallback_rounds"] == 2
    assert {s for r, s in slack_seen if r == 1} == {prioritised.FIRST_ROUND_SLACK_S}
    assert {s for r, s in slack_seen if r == 2} == {hcbs.START_SLACK_S}
    assert h.start_slack_s == hcbs.START_SLACK_S  # the constraint-tree search after it keeps its slack
