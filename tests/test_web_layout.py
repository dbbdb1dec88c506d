"""The live view on a phone, a tablet and a desktop screen, during a flight of eight vehicles and
after it: what the operator must see and reach is on screen and not covered (element bounding
boxes and hit tests in Debian's chromium), and what a frame says once a flight has ended (its
summary, no link alarms for a fleet that landed, only the actions that make sense).

The stations here have no vehicles behind them: links whose telemetry the test writes, a plan of
straight lines made flyable, a flight object in the state the test wants."""
from __future__ import annotations

import json
import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from gcs.daemon import DaemonThread, create_app
from gcs.flight import ClockAtEnd, FlightState
from gcs.supervisor import FlightReport, Snapshot, SupervisorState
from gcs.verdict import Mark, Verdict
from gcs.web.state import TRACK_MAX_POINTS, TRACK_STEP_M, decimate, frame, scene, tracks_json, ViewCache
from planner.flyable import flyable_plan
from planner.solution import SOLVED, Solution, TimedPath
from planner.verify import VerifyReport

from .test_web import ARTIFACTS, BROWSER_ARGS, _browser, fake_station

SIZES = [(390, 844), (768, 1024), (1440, 900)]
NAMES = [f"uav{k}" for k in range(1, 9)]
TAU_S = 8.0


# --- stations -------------------------------------------------------------------------------------
def straight_plan(fleet):
    """A plan object as ``gcs.planning.FleetPlan`` looks to the view: every vehicle straight from
    its start to its goal at 1 m/s (not deconflicted: only drawn here)."""
    from planner.maps.mapio import load_map

    paths = []
    for v in fleet.vehicles:
        a, b = np.array(v.start, dtype=float), np.array(v.goal, dtype=float)
        paths.append(TimedPath(v.name, np.array([0.0, float(np.hypot(*(b - a)))]), np.array([a, b])))
    solution = Solution(SOLVED, paths, planning_time_s=0.1)
    return SimpleNamespace(solution=solution, flyable=flyable_plan(solution), grid=load_map(fleet.map_path, 0.05),
                           encoded_min_separation_m=0.6)


def at(station, xy_by_name, armed=True, lost=False):
    """Put every fake vehicle at a map position, armed or not, its link lost or not."""
    geo = station.fleet.geo
    for name, xy in xy_by_name.items():
        link = station.links.links[name]
        lat, lon, _ = geo.to_wgs84(np.array(xy))
        link.telemetry.lat_deg, link.telemetry.lon_deg = float(lat), float(lon)
        link.telemetry.armed, link.lost = armed, lost


def flying_station():
    """Eight vehicles at their planned places at tau TAU_S, the flight running, one hold behind it."""
    station = fake_station({n: (1.0, 1.0) for n in NAMES})
    plan = straight_plan(station.fleet)
    station.plan = plan
    xy = {n: plan.flyable.paths[n].state(TAU_S)[0][0] for n in NAMES}
    at(station, xy)
    station.links.links["uav3"].telemetry.battery_pct = 20  # an alert to show
    report = FlightReport(holds=[(3.0, "operator hold")], min_separation_m=0.74,
                          min_separation_pair=("uav2", "uav7"), min_separation_tau_s=6.5)
    snap = Snapshot(TAU_S, 1.0, SupervisorState.RUNNING, [], {n: 0.05 for n in NAMES}, 0.74)
    station.flight = SimpleNamespace(state=FlightState.RUNNING, error=None, snapshot=snap, supervisor=None, plan=plan,
                                     flying_plan=plan, lost={}, report=report, names=NAMES, took_off=True,
                                     clock_at_end=None)
    return station


def ended_station(ok=True):
    """The same fleet after its flight: landed and disarmed at the goals, the links quiet, the
    flight judged (OK, or with a separation violation)."""
    station = flying_station()
    plan = station.plan
    at(station, {v.name: v.goal for v in station.fleet.vehicles}, armed=False, lost=True)
    f = station.flight
    f.state = FlightState.DONE
    f.clock_at_end = ClockAtEnd(tau_s=30.1, behind_s=2.4, vehicle_seconds=32.5)
    f.report.vehicle_seconds = 40.0  # the clock went on (an abort's landing): the view keeps the end's
    f.report.arrival_error_s = {n: 0.4 + 0.1 * k for k, n in enumerate(NAMES)}
    f.report.max_error_m = {n: 0.08 for n in NAMES}
    judged = VerifyReport(min_separation_m=0.612 if ok else 0.41, min_separation_pair=("uav4", "uav8"),
                          min_separation_t_s=12.3, min_separation_xy_m=(7.1, 6.9), min_clearance_m=0.21,
                          min_clearance_uav="uav5")
    marks = [] if ok else [Mark("uav4-uav8 0.410 m at t 12.3 s", [(7.0, 6.9), (7.3, 6.8)])]
    problems = [] if ok else ["uav4 and uav8 0.410 m apart at t 12.3 s, d_min is 0.5 m (telemetry)"]
    station.verdict = Verdict(problems=problems, exit_code=0 if ok else 6, report=judged, source="telemetry",
                              marks=marks)
    station.flown_tracks = {n: plan.flyable.paths[n].sampled(0.1).xy_m for n in NAMES}
    return station


# --- what a frame says -----------------------------------------------------------------------------
def test_after_a_landing_quiet_links_are_no_alarm_but_a_silent_armed_vehicle_is():
    station = ended_station()
    f = frame(station)
    assert not [a for a in f["alerts"] if "link lost" in a["text"]], f["alerts"]
    assert {v["link"] for v in f["vehicles"]} == {"quiet after landing"}
    station.links.links["uav2"].telemetry.armed = True  # it said it was armed when it fell silent
    f = frame(station)
    assert [a["text"] for a in f["alerts"] if "link lost" in a["text"]] == ["uav2: link lost (no HEARTBEAT for "
                                                                             f"{f['vehicles'][1]['link_age_s']:.1f} s)"]
    station.links_closed = True  # the demo let go of its links: silence is no news of the vehicles
    f = frame(station)
    assert not [a for a in f["alerts"] if "link lost" in a["text"]] and f["vehicles"][1]["link"] == "closed"
    station.links_closed = False
    station.flight.state = FlightState.RUNNING  # while it flies every lost link is an alarm
    at(station, {"uav1": (1.0, 1.0)}, armed=False, lost=True)
    assert any(a["text"].startswith("uav1: link lost") for a in frame(station)["alerts"])


def test_a_frame_after_the_flight_has_its_summary_and_only_the_actions_that_make_sense():
    station = ended_station()
    f = frame(station)
    sm = f["summary"]
    assert sm["verdict"]["line"] == "FLIGHT OK" and sm["state"] == "done"
    assert sm["flight_s"] == 32.5 and sm["behind_s"] == 2.4 and sm["plan_s"] == pytest.approx(
        station.plan.flyable.end_s, abs=1e-3)
    assert sm["holds"] == [{"tau_s": 3.0, "why": "operator hold"}]
    assert [a["name"] for a in sm["arrivals"]] == NAMES and sm["arrivals"][0]["arrival_error_s"] == 0.4
    assert sm["flown"]["pair"] == ["uav4", "uav8"] and sm["flown"]["min_separation_m"] == 0.612
    assert sm["flown"]["clearance_uav"] == "uav5" and sm["flown"]["xy_m"] == [7.1, 6.9]
    assert f["flight"]["behind_s"] == 2.4 and f["flight"]["tau_s"] == 30.1  # frozen at the flight's end
    acts = f["actions"]
    assert acts["start"] and "flown" in acts["start"]  # the fleet stands at the goals, not the starts
    assert acts["hold"] and acts["resume"] and acts["abort"]  # nothing flies, everyone disarmed
    assert acts["plan"] is None
    station.plan = straight_plan(station.fleet)  # a new plan: start once it is uploaded
    station.uploaded_plan = None
    assert "upload" in frame(station)["actions"]["start"]
    station.uploaded_plan = station.plan
    assert frame(station)["actions"]["start"] is None
    json.dumps(f, allow_nan=False)


def test_while_flying_hold_and_abort_make_sense_and_start_does_not():
    f = frame(flying_station())
    acts = f["actions"]
    assert acts["hold"] is None and acts["abort"] is None
    assert acts["start"] and acts["plan"] and acts["upload"] and acts["resume"]
    assert f["summary"] is None


def test_the_closest_pair_now_and_so_far_names_the_two_vehicles():
    station = flying_station()
    f = frame(station)
    sep = f["separation"]
    xy = {v["name"]: np.array(v["xy_m"]) for v in f["vehicles"]}
    d = {(a, b): float(np.hypot(*(xy[a] - xy[b]))) for a in NAMES for b in NAMES if a < b}
    pair = min(d, key=d.get)
    assert sep["now"] == {"pair": list(pair), "distance_m": pytest.approx(d[pair], abs=2e-3)}
    assert sep["so_far"]["pair"] == ["uav2", "uav7"] and sep["so_far"]["distance_m"] == 0.74
    assert sep["so_far"]["t_s"] == 6.5 and sep["d_min_m"] == station.fleet.d_min_m
    judged = frame(ended_station())["separation"]["so_far"]  # after the flight: what planner.verify judged
    assert judged["pair"] == ["uav4", "uav8"] and judged["distance_m"] == 0.612 and "planner.verify" in judged["source"]


def test_holds_and_the_first_violation_are_marked_where_they_were():
    station = ended_station(ok=False)
    marks = frame(station)["marks"]
    hold, = marks["holds"]
    assert hold["why"] == "operator hold" and sorted(hold["points"]) == NAMES
    planned = station.plan.flyable.paths["uav1"].state(3.0)[0][0]
    assert hold["points"]["uav1"] == pytest.approx(list(planned), abs=1e-3)
    assert marks["first_violation"]["label"].startswith("uav4-uav8") and len(marks["first_violation"]["points"]) == 2
    assert frame(station)["summary"]["verdict"]["ok"] is False


def test_the_planned_paths_carry_time_marks_every_five_seconds():
    station = flying_station()
    sc = scene(station, ViewCache())
    path = station.plan.flyable.paths["uav1"]
    marks = sc["paths"]["uav1"]["marks"]
    assert [m[0] for m in marks] == [5.0 * k for k in range(1, math.ceil(path.arrival_s / 5.0))]
    assert marks[0][1:] == pytest.approx(list(path.state(5.0)[0][0]), abs=1e-3)
    assert sc["time_mark_s"] == 5.0


def _lab(hex_colour: str) -> np.ndarray:
    import cv2

    rgb = np.array([[[int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)]]], np.float32) / 255.0
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2Lab)[0, 0]


def test_the_vehicle_colours_are_far_apart():
    sc = scene(flying_station(), ViewCache())
    colours = [v["colour"] for v in sc["vehicles"]]
    from planner.draw import palette

    assert colours == ["#{:02x}{:02x}{:02x}".format(*rgb) for rgb in palette(8)]  # paths.png's colours
    labs = [_lab(c) for c in colours]
    closest = min(float(np.linalg.norm(a - b)) for i, a in enumerate(labs) for b in labs[i + 1:])
    assert closest > 25.0, closest  # CIE76: the old palette had uav4/uav8 and uav2/uav7 close


def test_a_flown_track_is_kept_whole_but_decimated():
    t = np.linspace(0.0, 1800.0, 180_001)  # half an hour at 100 Hz, 300 m round a circle
    xy = np.c_[np.cos(t / 30.0) * 5.0, np.sin(t / 30.0) * 5.0]
    out = np.array(decimate(xy))
    assert TRACK_MAX_POINTS / 2 <= len(out) <= TRACK_MAX_POINTS + 1
    assert out[0] == pytest.approx(xy[0], abs=1e-3) and out[-1] == pytest.approx(xy[-1], abs=1e-3)
    steps = np.hypot(*np.diff(out, axis=0).T)
    assert steps[:-1].min() >= TRACK_STEP_M - 1e-3 and steps.max() < 0.5  # the circle, not a few chords of it
    still = decimate(np.zeros((500, 2)))
    assert len(still) == 2  # a vehicle standing still: its first and last point
    tracks = tracks_json(ended_station())
    assert tracks["source"] == "flight logs" and sorted(tracks["tracks"]) == NAMES


# --- the page at three sizes -----------------------------------------------------------------------
IN_VIEW_JS = """sel => {
  const e = document.querySelector(sel);
  if (!e) return `${sel}: not on the page`;
  const r = e.getBoundingClientRect();
  if (r.width < 1 || r.height < 1) return `${sel}: not shown (${r.width}x${r.height})`;
  if (r.left < -0.5 || r.top < -0.5 || r.right > innerWidth + 0.5 || r.bottom > innerHeight + 0.5)
    return `${sel}: outside the ${innerWidth}x${innerHeight} viewport at ${r.left},${r.top} - ${r.right},${r.bottom}`;
  // the middle and four points near the edges (rounded corners are not the element's to hit)
  const mx = (r.left + r.right) / 2, my = (r.top + r.bottom) / 2;
  const ix = Math.min(r.height / 2, r.width / 4), iy = Math.min(2, r.height / 4);
  for (const [x, y] of [[mx, my], [r.left + ix, my], [r.right - ix, my], [mx, r.top + iy], [mx, r.bottom - iy]]) {
    const hit = document.elementFromPoint(x, y);
    if (!hit || !(hit === e || e.contains(hit)))
      return `${sel}: covered at ${x.toFixed(0)},${y.toFixed(0)} by ${hit ? hit.outerHTML.slice(0, 80) : "nothing"}`;
  }
  return null;
}"""

ALWAYS = ["#fleet-state", "#tau", "#fleet-box", "#sep-now", "#sep-so-far", "#alerts-box h2", "#alerts li",
          "button[data-action=hold]", "button[data-action=abort]"]


def assert_in_view(page, selectors):
    problems = [p for p in (page.evaluate(IN_VIEW_JS, s) for s in selectors) if p]
    assert not problems, problems


def assert_map_usable(page, width, height):
    """The map takes a good part of the screen and its middle is the map itself (nothing over it)."""
    box = page.eval_on_selector("#map", "e => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; }")
    assert box[2] >= min(0.9 * width, 0.5 * width + 300) - 1 and box[3] >= 0.3 * height, (box, width, height)
    hit = page.evaluate("""([x, y]) => { const e = document.elementFromPoint(x, y); return !!e && !!e.closest('#map'); }""",
                        [box[0] + box[2] * 0.45, box[1] + box[3] * 0.6])
    assert hit, "the middle of the map is covered"


def assert_every_card_reachable(page):
    """Each vehicle card, scrolled into view in its list, is on screen and uncovered, and Hold and
    Abort still are (they are not in the scrolled list)."""
    for n in NAMES:
        page.eval_on_selector(f".vehicle-card[data-vehicle='{n}']", "e => e.scrollIntoView({block: 'nearest'})")
        assert_in_view(page, [f".vehicle-card[data-vehicle='{n}']", "button[data-action=hold]",
                              "button[data-action=abort]", "#fleet-state"])


def shot(page, name):
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name))


@pytest.fixture(scope="module")
def chromium():
    sync_playwright, exe = _browser()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=BROWSER_ARGS)
        yield browser
        browser.close()


def serve(station):
    return DaemonThread(create_app(station, token="s3cret")).start()


def open_page(chromium, url, width, height):
    page = chromium.new_page(viewport={"width": width, "height": height})
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url + "/?token=s3cret")
    page.wait_for_selector(".vehicle-card[data-vehicle='uav8'] [data-field=activity]:not(:empty)")
    page.wait_for_function("document.querySelector('#live').dataset.live === 'yes'")
    return page, errors


@pytest.mark.slow
@pytest.mark.parametrize("width,height", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_the_page_in_flight_fits_the_screen(chromium, width, height):
    api = serve(flying_station())
    try:
        page, errors = open_page(chromium, api.url, width, height)
        page.wait_for_function("document.querySelectorAll('#layer-paths polyline').length === 8")
        assert page.eval_on_selector("#fleet-state", "e => e.dataset.state") == "running"
        assert_in_view(page, ALWAYS)
        assert_map_usable(page, width, height)
        assert not page.is_disabled("button[data-action=hold]") and not page.is_disabled("button[data-action=abort]")
        assert page.is_disabled("button[data-action=start]")
        so_far = page.inner_text("#sep-so-far")
        assert "uav2 – uav7" in so_far and "0.74 m" in so_far, so_far
        assert "d_min 0.5 m" in page.inner_text("#sep-now")
        assert page.eval_on_selector_all("#layer-paths circle.time-mark", "es => es.length") > 8
        assert page.eval_on_selector_all("#layer-marks g.hold-mark", "es => es.length") == 8  # one hold, every vehicle
        shot(page, f"live-view-flying-{width}x{height}.png")
        assert_every_card_reachable(page)
        assert not errors, errors
        page.close()
    finally:
        api.stop()


@pytest.mark.slow
@pytest.mark.parametrize("width,height", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
def test_the_page_after_the_flight_shows_its_summary(chromium, width, height):
    api = serve(ended_station(ok=width != 768))  # the tablet's flight failed: its picture must say so
    try:
        page, errors = open_page(chromium, api.url, width, height)
        page.wait_for_selector("#summary-box:not([hidden])")
        page.wait_for_function("document.querySelectorAll('#layer-trails polyline.trail').length === 8")
        assert_in_view(page, ["#fleet-state", "#tau", "#alerts-box h2", "#fleet-box", "#verdict",
                              "button[data-action=abort]"])
        assert_map_usable(page, width, height)
        summary = page.inner_text("#summary")
        verdict = "FLIGHT OK" if width != 768 else "FLIGHT FAILED: uav4 and uav8 0.410 m apart"
        assert verdict in summary and "32.5 s for a" in summary and "operator hold" in summary
        assert "uav4 and uav8" in summary and "uav5" in summary and "+0.40 s" in summary
        assert "link lost" not in page.inner_text("#alerts").lower()
        assert "LINK LOST" not in page.inner_text("#vehicles")
        for action in ("start", "hold", "resume", "abort"):
            assert page.is_disabled(f"button[data-action={action}]"), action
        assert "flown" in page.get_attribute("button[data-action=start]", "title")
        behind = page.inner_text("#behind")
        time.sleep(0.5)
        assert page.inner_text("#behind") == behind == "2.4 s"  # it stopped counting with the flight
        # the flown tracks are whole (the plan's length, not the last seconds) and drawn over the plan
        n_points = page.eval_on_selector("#layer-trails polyline.trail[data-name=uav1]",
                                         "e => e.getAttribute('points').split(' ').length")
        assert n_points > 50, n_points
        assert page.evaluate("""() => !!(document.querySelector('#layer-paths').compareDocumentPosition(
                                 document.querySelector('#layer-trails')) & Node.DOCUMENT_POSITION_FOLLOWING)""")
        # the still layers (plan, goals) and the moving ones (vehicles, tracks) are drawn to one scale,
        # also after the toolbar grew a row for the verdict: every vehicle is on its goal's square
        off = page.evaluate("""() => [...document.querySelectorAll('#layer-ends rect.goal')].map(r => {
            const g = document.querySelector(`g.vehicle[data-name="${r.dataset.name}"]`);
            const [x, y] = g.getAttribute('transform').match(/-?[0-9.]+/g).map(Number);
            return Math.hypot(x - (+r.getAttribute('x') + 5), y - (+r.getAttribute('y') + 5)); })""")
        assert len(off) == 8 and max(off) < 3, off
        violations = page.eval_on_selector_all("#layer-marks g.violation-mark", "es => es.length")
        assert violations == (0 if width != 768 else 2)
        assert page.get_attribute("#map-pane", "data-verdict") == ("ok" if width != 768 else "failed")
        shot(page, f"live-view-ended-{width}x{height}.png")
        assert not errors, errors
        page.close()
    finally:
        api.stop()


def test_the_supervisor_names_the_closest_pair_so_far_and_when():
    """What the page shows as the closest pair so far during a flight is the supervisor's own
    measure (``FlightReport.min_separation_*``), with the two names and the fleet time."""
    from .test_supervisor import fly_steps, setup

    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    rep = sup.report
    assert rep.min_separation_pair == ("uav1", "uav2") and rep.min_separation_m == pytest.approx(4.0, abs=0.05)
    assert 0.0 <= rep.min_separation_tau_s <= sup.fleet_clock.tau_s
