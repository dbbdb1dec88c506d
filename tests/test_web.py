"""The operator's live view (gcs.web): its routes behind the daemon's token, what a frame says, and
the page itself in a real browser (Debian's chromium driven by Playwright) while a fleet flies."""
from __future__ import annotations

import dataclasses
import json
import re
import shutil
import time
import urllib.error
import urllib.request
from importlib import resources
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from gcs.daemon import DaemonThread, create_app
from gcs.demo import DEMO_FLEET
from gcs.link import COPTER_MODES, Telemetry
from gcs.web import STREAM_HZ, ViewSource
from gcs.web.state import frame
from mission_io.fleet import load_fleet

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
BROWSER_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]


# --- a station without vehicles behind it: links whose telemetry the test writes -----------------
@dataclasses.dataclass
class FakeLink:
    telemetry: Telemetry
    lost: bool = False


def fake_station(xy_by_name: dict, **telemetry) -> ViewSource:
    fleet = load_fleet(DEMO_FLEET)
    fleet = dataclasses.replace(fleet, vehicles=fleet.vehicles[:len(xy_by_name)])
    links = {}
    for v in fleet.vehicles:
        lat, lon, _ = fleet.geo.to_wgs84(np.array(xy_by_name[v.name]))
        t = Telemetry(lat_deg=float(lat), lon_deg=float(lon), alt_rel_m=3.0, mode=COPTER_MODES["GUIDED"], armed=True,
                      vel_ne_m_s=(0.0, 0.0), gps_fix=3, satellites=10, battery_pct=80, battery_v=16.2,
                      last_heartbeat=time.monotonic(), **telemetry)
        links[v.name] = FakeLink(t)
    return ViewSource(fleet, SimpleNamespace(links=links))


def test_a_frame_names_each_vehicles_nearest_neighbour_and_alerts_below_d_min():
    station = fake_station({"uav1": (2.0, 2.0), "uav2": (2.0, 2.6), "uav3": (8.0, 3.0)})
    f = frame(station)
    by = {v["name"]: v for v in f["vehicles"]}
    assert by["uav1"]["nearest"] == {"name": "uav2", "distance_m": pytest.approx(0.6, abs=1e-3)}
    assert by["uav3"]["nearest"]["name"] == "uav2"
    assert by["uav1"]["xy_m"] == pytest.approx([2.0, 2.0], abs=1e-3)
    assert by["uav1"]["mode"] == "GUIDED" and by["uav1"]["gps_fix"] == "3D fix" and by["uav1"]["link"] == "ok"
    assert not any("apart" in a["text"] for a in f["alerts"])  # d_min is 0.5 m
    station.links.links["uav2"].telemetry.lat_deg -= 2e-6  # about 0.22 m south: closer than d_min
    alerts = [a for a in frame(station)["alerts"] if "apart" in a["text"]]
    assert len(alerts) == 1 and alerts[0]["level"] == "error" and "uav1 and uav2" in alerts[0]["text"]


def test_a_frame_says_lost_links_bad_gps_low_battery_and_the_heading_in_the_map_frame():
    station = fake_station({"uav1": (2.0, 2.0), "uav2": (6.0, 2.0)}, heading_deg=90.0)
    link = station.links.links["uav2"]
    link.lost, link.telemetry.gps_fix, link.telemetry.battery_pct = True, 1, 12
    f = frame(station)
    texts = " | ".join(a["text"] for a in f["alerts"])
    assert "uav2: link lost" in texts and "uav2: GPS no fix" in texts and "uav2: battery 12 %" in texts
    assert "uav1" not in texts
    by = {v["name"]: v for v in f["vehicles"]}
    assert by["uav2"]["link"] == "lost"
    assert by["uav1"]["heading_deg"] == pytest.approx(0.0, abs=0.1)  # east is the map's +x (yaw 0)
    json.dumps(f, allow_nan=False)  # what the stream sends is plain JSON


def test_a_frame_says_which_vehicle_was_lost_and_that_the_others_were_replanned():
    from gcs.flight import FlightState

    station = fake_station({"uav1": (2.0, 2.0), "uav2": (6.0, 2.0)})
    station.flight = SimpleNamespace(state=FlightState.RUNNING, error=None, snapshot=None, supervisor=None,
                                     plan=None, flying_plan=None, lost={"uav2": (6.04, "link lost")})
    f = frame(station)
    assert f["flight"]["lost"] == {"uav2": {"tau_s": 6.04, "trouble": "link lost"}}
    texts = [a["text"] for a in f["alerts"] if a["level"] == "error"]
    assert any(t.startswith("uav2 lost at tau 6.0 s (link lost)") and "replanned" in t for t in texts), texts
    json.dumps(f, allow_nan=False)


def test_the_stream_is_fast_enough():
    assert STREAM_HZ >= 5.0


def test_the_page_loads_nothing_from_elsewhere():
    static = resources.files("gcs.web") / "static"
    names = {p.name for p in static.iterdir()}
    assert {"index.html", "app.js", "style.css"} <= names
    page = (static / "index.html").read_text()
    for ref in re.findall(r'(?:src|href)="([^"]+)"', page):
        assert not re.match(r"[a-z]+:", ref) or ref.startswith("data:"), ref
        if ref.startswith("static/"):
            assert ref.removeprefix("static/") in names, ref
    for name in names:
        text = (static / name).read_text()
        urls = set(re.findall(r"https?://[^\s\"')]+", text)) - {"http://www.w3.org/2000/svg"}
        assert not urls, f"{name} refers to {urls}"


# --- over HTTP, behind the daemon's token ---------------------------------------------------------
def _get(url: str, headers=None, method="GET"):
    req = urllib.request.Request(url, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as resp:
            return resp.status, dict(resp.headers), resp.read()
    except urllib.error.HTTPError as exc:
        return exc.code, dict(exc.headers), exc.read()


@pytest.fixture()
def guarded_view():
    station = fake_station({"uav1": (2.0, 2.0), "uav2": (6.0, 2.0), "uav3": (10.0, 2.0)})
    api = DaemonThread(create_app(station, token="s3cret")).start()
    yield api.url
    api.stop()


def test_the_page_takes_the_token_once_from_the_address_then_from_its_cookie(guarded_view):
    url = guarded_view
    status, headers, body = _get(url + "/")
    assert status == 401 and headers["content-type"].startswith("text/html") and b"/?token=TOKEN" in body
    assert _get(url + "/?token=wrong")[0] == 401
    assert _get(url + "/view/plan", {"Cookie": "gcs_token=wrong"})[0] == 401
    status, headers, body = _get(url + "/?token=s3cret")
    assert status == 200 and b'<svg id="map"' in body
    cookie = headers["set-cookie"]
    assert cookie.startswith("gcs_token=s3cret;") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    jar = {"Cookie": "gcs_token=s3cret"}
    status, headers, body = _get(url + "/static/app.js", jar)
    assert status == 200 and headers["content-type"].startswith("text/javascript")
    status, _, body = _get(url + "/view/plan", jar)
    scene = json.loads(body)
    assert [v["name"] for v in scene["vehicles"]] == ["uav1", "uav2", "uav3"]
    assert len({v["colour"] for v in scene["vehicles"]}) == 3 and scene["plan"] is None
    assert {"plan", "upload", "start", "hold", "abort"} <= set(scene["actions"])
    status, headers, png = _get(url + "/view/map.png", jar)
    assert status == 200 and png.startswith(b"\x89PNG")
    assert _get(url + "/view/plan", {"Authorization": "Bearer s3cret"})[0] == 200  # the API's own way


def test_the_stream_pushes_frames_of_every_vehicle(guarded_view):
    req = urllib.request.Request(guarded_view + "/view/stream", headers={"Cookie": "gcs_token=s3cret"})
    frames = []
    with urllib.request.urlopen(req, timeout=10) as resp:
        assert resp.headers["content-type"].startswith("text/event-stream")
        while len(frames) < 3:
            line = resp.readline().decode()
            if line.startswith("data: "):
                frames.append(json.loads(line[6:]))
    assert all([v["name"] for v in f["vehicles"]] == ["uav1", "uav2", "uav3"] for f in frames)
    assert frames[0]["flight"]["state"] == "idle"


def test_a_page_of_another_site_cannot_send_fleet_actions(guarded_view):
    status, _, body = _get(guarded_view + "/abort", {"Cookie": "gcs_token=s3cret", "Origin": "http://evil.example"},
                           method="POST")
    assert status == 403 and b"another site" in body


def test_the_lrcg_of_the_map(guarded_view):
    status, _, body = _get(guarded_view + "/view/lrcg", {"Cookie": "gcs_token=s3cret"})
    g = json.loads(body)
    assert status == 200 and g["vertices"] and g["channels"]
    assert all(len(c["centres"]) == len(c["radii"]) for c in g["channels"])


def test_the_demo_view_offers_what_a_running_flight_takes():
    from gcs.cli import build_parser
    from gcs.web import LiveView

    args = build_parser().parse_args(["demo", "--view"])
    assert args.view and args.view_wait > 0
    view = LiveView(fake_station({"uav1": (2.0, 2.0), "uav2": (6.0, 2.0)})).start()
    try:
        assert view.url.startswith("http://127.0.0.1:") and not view.wait_for_browser(0.0)
        assert _get(view.url)[0] == 200
        assert json.loads(_get(view.url + "view/plan")[2])["actions"] == ["hold", "resume", "abort"]
        status, _, body = _get(view.url + "hold", method="POST")
        assert status == 409 and b"no flight" in body
        with urllib.request.urlopen(view.url + "view/stream", timeout=10) as resp:
            resp.readline()
            assert view.wait_for_browser(5.0)
    finally:
        view.stop()


# --- the page in a real browser while the fleet flies --------------------------------------------
def _browser():
    """Playwright's chromium on Debian's browser, or a skip that says what is missing."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("no browser test: Playwright for Python is not installed (pip install -e '.[test]')")
    exe = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
    if exe is None:
        pytest.skip("no browser test: Debian's chromium is not installed (apt-get install -y chromium; .ci/run "
                    "installs it where apt is available)")
    return sync_playwright, exe


def _markers(page) -> dict:
    return page.eval_on_selector_all(
        "g.vehicle", "gs => Object.fromEntries(gs.map(g => [g.dataset.name, [+g.dataset.x, +g.dataset.y]]))")


@pytest.mark.slow
@pytest.mark.flight
@pytest.mark.xdist_group("flights")
def test_the_page_shows_the_fleet_flying_and_holding_in_a_browser(tmp_path, capsys):
    from gcs.daemon import GroundStation
    from gcs.demo import sim_for_fleet

    sync_playwright, exe = _browser()
    fleet = load_fleet(DEMO_FLEET)
    server = sim_for_fleet(dataclasses.replace(fleet, vehicles=fleet.vehicles[:3]), speedup=3.0,
                           readiness_s=1.0).start()
    station = GroundStation(server.fleet)
    api = DaemonThread(create_app(station, token="s3cret")).start()
    names = [v.name for v in server.fleet.vehicles]
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=BROWSER_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            errors = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(api.url + "/?token=s3cret")
            assert "token" not in page.url  # the page took it out of the address bar
            page.wait_for_selector(".vehicle-card[data-vehicle='uav3']")
            page.wait_for_function("document.querySelector('#live').dataset.live === 'yes'")

            page.click("button[data-action=plan]")
            page.wait_for_function("document.querySelectorAll('#layer-paths polyline').length === 3", timeout=30_000)
            page.click("button[data-action=upload]")
            page.wait_for_selector("#log li:has-text('upload: 3/3 vehicles ok')", timeout=30_000)
            page.click("button[data-action=start]")
            assert page.is_visible("#confirm") and "Start" in page.inner_text("#confirm-title")
            page.click("#confirm-ok")
            page.wait_for_function("document.querySelector('#fleet-state').dataset.state === 'running'",
                                   timeout=40_000)

            before = _markers(page)
            assert sorted(before) == names
            page.wait_for_function(
                """before => Object.entries(before).every(([n, [x, y]]) => {
                     const g = document.querySelector(`g.vehicle[data-name="${n}"]`);
                     return Math.hypot(+g.dataset.x - x, +g.dataset.y - y) > 1.0; })""",
                arg=before, timeout=20_000)

            page.click("button[data-action=hold]")
            page.wait_for_function(
                """names => document.querySelector('#fleet-state').dataset.state === 'holding' &&
                     names.every(n => document.querySelector(
                       `.vehicle-card[data-vehicle="${n}"] [data-field=activity]`).dataset.activity === 'holding')""",
                arg=names, timeout=20_000)
            assert all(server.vehicle(v.sysid).mode == COPTER_MODES["GUIDED"] for v in server.fleet.vehicles)
            assert "operator hold" in page.inner_text("#alerts")
            so_far = page.inner_text("#sep-so-far")  # the fleet's closest pair so far, by name
            assert re.search(r"uav\d – uav\d\s+\d+\.\d\d m at τ", so_far), so_far
            shot = tmp_path / "live-view-holding.png"
            page.screenshot(path=str(shot))
            ARTIFACTS.mkdir(exist_ok=True)
            shutil.copy(shot, ARTIFACTS / shot.name)
            with capsys.disabled():
                print(f"\nlive view screenshot: {shot} (and {ARTIFACTS / shot.name})")
            # on a phone and a tablet too: the map, the fleet's state, tau, the alerts, Hold and Abort
            # on screen and not covered (tests/test_web_layout.py checks eight vehicles the same way)
            from .test_web_layout import SIZES, assert_in_view, assert_map_usable

            for width, height in SIZES:
                page.set_viewport_size({"width": width, "height": height})
                page.wait_for_timeout(300)
                page.screenshot(path=str(ARTIFACTS / f"live-view-holding-{width}x{height}.png"))
                assert_in_view(page, ["#fleet-state", "#tau", "#fleet-box", "#alerts li", "button[data-action=resume]",
                                      "button[data-action=hold]", "button[data-action=abort]"])
                assert_map_usable(page, width, height)
            page.set_viewport_size({"width": 1400, "height": 860})

            page.click("button[data-action=abort]")
            page.click("#confirm-cancel")  # abort asks first; cancelled, the fleet still holds
            assert page.get_attribute("#fleet-state", "data-state") == "holding" and not page.is_visible("#confirm")
            page.click("button[data-action=abort]")
            page.click("#confirm-ok")
            page.wait_for_function("document.querySelector('#fleet-state').dataset.state === 'aborted'",
                                   timeout=20_000)
            # the flight has ended: its summary and verdict, nothing to start, hold or resume, the
            # clock's lateness no longer counting
            page.wait_for_selector("#summary .verdict-line:has-text('FLIGHT FAILED')", timeout=40_000)
            assert "aborted" in page.inner_text("#summary")
            for action in ("start", "hold", "resume"):
                assert page.is_disabled(f"button[data-action={action}]"), action
            behind = page.inner_text("#behind")
            page.wait_for_timeout(1500)
            assert page.inner_text("#behind") == behind
            assert page.eval_on_selector_all("#layer-trails polyline.trail", "es => es.length") == 3
            page.screenshot(path=str(ARTIFACTS / "live-view-aborted.png"))
            assert not errors, errors
            browser.close()
    finally:
        api.stop()
        station.close()
        server.stop()
