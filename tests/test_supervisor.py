"""The supervisor and its fleet clock on a stepped clock with fake links (no sockets, no threads)."""
from __future__ import annotations

import numpy as np
import pytest

from gcs.bench.stepped import FakeLink, SteppedClock
from gcs.fleet_clock import FleetClock
from gcs.link import COPTER_MODES
from gcs.supervisor import LATE_RATE, LATE_STEP_S, HoldReason, Supervisor, SupervisorState
from mission_io.geo import GeoFrame
from planner.flyable import flyable_plan
from planner.maps.grid import OccupancyGrid
from planner.solution import SOLVED, Solution, TimedPath

GEO = GeoFrame(47.397742, 8.545594, 488.0, 20.0)
GRID = OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05, (0.0, 0.0), "<empty 10 m>")


def two_uav_plan():
    a = TimedPath("uav1", np.array([0.0, 7.0]), np.array([[1.0, 1.0], [8.0, 1.0]]))
    b = TimedPath("uav2", np.array([0.0, 7.0]), np.array([[1.0, 5.0], [8.0, 5.0]]))
    return flyable_plan(Solution(SOLVED, [a, b]))


def setup(margin=0.2):
    clock = SteppedClock()
    fly = two_uav_plan()
    links = {n: FakeLink(n, k + 1, clock, GEO) for k, n in enumerate(fly.paths)}
    sup = Supervisor(links, fly, GEO, {n: 3.0 for n in links}, GRID, 0.5, 0.15, margin, 10.0, clock=clock)
    return clock, fly, links, sup


def fly_steps(clock, fly, links, sup, n, lag_s=None, dt=0.1):
    """n steps; every vehicle tracks its trajectory perfectly, except those in ``lag_s``."""
    snap = None
    for _ in range(n):
        tau = sup.fleet_clock.tau_s
        for name, link in links.items():
            behind = (lag_s or {}).get(name, 0.0)
            p, v, _ = fly.paths[name].state(max(0.0, tau - behind))
            link.be_at(p[0], v[0] * sup.fleet_clock.rate)
        clock.t += dt
        snap = sup.step()
    return snap


def test_the_clock_runs_at_full_rate_when_everybody_keeps_up_and_ends_at_the_goals():
    clock, fly, links, sup = setup()
    snap = fly_steps(clock, fly, links, sup, 40)
    assert snap.rate == 1.0 and not snap.holds
    snap = fly_steps(clock, fly, links, sup, 150)
    assert snap.state is SupervisorState.DONE
    assert sup.report.arrival_error_s.keys() == {"uav1", "uav2"}
    assert links["uav1"].target_speed() < 1e-6  # the last target is the goal, at rest


def test_one_late_vehicle_slows_the_whole_fleet():
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    # uav2 falls 0.17 s (0.17 m) behind: beyond half the 0.2 m margin
    snap = fly_steps(clock, fly, links, sup, 10, lag_s={"uav2": 0.17})
    assert snap.rate < 0.9
    # uav1, which is on time, is asked to fly slower too: its target speed follows the rate
    assert links["uav1"].target_speed() < 0.95 * 1.0
    assert sup.report.slow_s > 0


def fly_steps_off(clock, fly, links, sup, n, name, offset_along_m, offset_across_m):
    """n steps; every vehicle on its trajectory, ``name`` off it (along: + ahead; across: + left)."""
    snap = None
    for _ in range(n):
        tau = sup.fleet_clock.tau_s
        for other, link in links.items():
            p, v, _ = fly.paths[other].state(tau)
            p, v = p[0], v[0] * sup.fleet_clock.rate
            if other == name:
                way = (fly.paths[other].state(tau + 0.5)[0] - fly.paths[other].state(tau - 0.5)[0])[0]
                way = way / np.hypot(*way)
                p = p + offset_along_m * way + offset_across_m * np.array([-way[1], way[0]])
            link.be_at(p, v)
        clock.t += 0.1
        snap = sup.step()
    return snap


@pytest.mark.parametrize("along_m,across_m,slows", [(0.15, 0.0, False), (-0.15, 0.0, True), (0.0, 0.15, True),
                                                    (0.12, 0.12, True)])
def test_only_a_late_or_off_path_vehicle_slows_the_fleet_not_an_early_one(along_m, across_m, slows):
    """0.12-0.17 m off (between half the 0.2 m margin and the margin): behind or beside its path the
    fleet waits for it; ahead on its path (ArduCopter braking for a stop) a slower clock would only
    leave it further ahead, so the fleet flies on."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    snap = fly_steps_off(clock, fly, links, sup, 10, "uav2", along_m, across_m)
    assert not snap.holds
    assert (snap.rate < 0.9) == slows, snap.rate
    assert snap.errors_m["uav2"] == pytest.approx(np.hypot(along_m, across_m), abs=0.01)  # reported in full


@pytest.mark.parametrize("since_step_s", [0.05, 0.3])  # within a step; a hold-up of the loop
def test_a_position_taken_after_the_last_step_is_judged_against_the_trajectory_at_its_own_time(since_step_s):
    """The vehicles fly on between the supervisor's steps (ArduCopter moves each target on by its
    velocity): a position taken since the last step is where the trajectory is at that time, not
    ahead of it by the flight since that step's tau (a false hold after a 0.3 s hold-up)."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    assert sup.fleet_clock.rate == 1.0
    tau = sup.fleet_clock.tau_s
    clock.t += since_step_s
    for name, link in links.items():
        p, v, _ = fly.paths[name].state(tau + since_step_s)
        link.be_at(p[0], v[0])
    snap = sup.step()
    # never a hold for tracking error; a step 0.3 s late slows the clock for being late (its own count)
    assert not snap.holds
    assert sup.report.late_steps == (0 if since_step_s < LATE_STEP_S else 1)
    assert max(snap.errors_m.values()) < 0.01, snap.errors_m


def test_a_lost_link_stops_the_fleet_and_it_goes_on_once_the_vehicle_is_back():
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    links["uav1"].lost = True
    snap = fly_steps(clock, fly, links, sup, 30)
    assert snap.rate == 0.0 and HoldReason.LINK_LOST.value in snap.holds
    tau_held = snap.tau_s
    assert fly_steps(clock, fly, links, sup, 5).tau_s == tau_held  # a hold is a stopped clock
    links["uav1"].lost = False
    snap = fly_steps(clock, fly, links, sup, 20)
    assert snap.rate > 0 and snap.tau_s > tau_held and not snap.holds
    assert [why for _, why in sup.report.holds] == [HoldReason.LINK_LOST.value]


def test_a_vehicle_that_leaves_guided_holds_the_fleet_and_the_log_names_it(caplog):
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    links["uav2"].telemetry.mode = COPTER_MODES["LOITER"]
    with caplog.at_level("WARNING", logger="gcs.supervisor"):
        snap = fly_steps(clock, fly, links, sup, 30)
    assert snap.rate == 0.0 and HoldReason.NOT_GUIDED.value in snap.holds
    assert f"{HoldReason.NOT_GUIDED.value} (uav2)" in caplog.text


def test_a_hold_for_trouble_that_does_not_clear_ends_in_hold_expired_naming_the_vehicle():
    clock, fly, links, sup = setup()
    sup.hold_limit_s = 10.0
    fly_steps(clock, fly, links, sup, 30)
    links["uav2"].telemetry.mode = COPTER_MODES["LOITER"]
    snap = fly_steps(clock, fly, links, sup, 95)  # 9.5 s of hold
    assert snap.state is SupervisorState.HOLDING and 9.0 <= snap.held_s <= 10.0
    snap = fly_steps(clock, fly, links, sup, 10)
    assert snap.state is SupervisorState.HOLD_EXPIRED
    held_s, why = sup.report.hold_expired
    assert held_s > 10.0 and HoldReason.NOT_GUIDED.value in why and "uav2" in why


def test_an_operator_hold_has_no_limit():
    clock, fly, links, sup = setup()
    sup.hold_limit_s = 5.0
    fly_steps(clock, fly, links, sup, 30)
    sup.hold()
    snap = fly_steps(clock, fly, links, sup, 200)  # 20 s
    assert snap.state is SupervisorState.HOLDING and snap.held_s == 0.0 and sup.report.hold_expired is None


def test_a_long_hold_is_said_when_it_begins_and_then_every_few_seconds_not_every_second():
    """``run`` on the stepped clock: nobody moves (the vehicles hover at their starts) and uav2 is
    in LOITER, so the fleet holds from the start and the hold expires at its limit."""
    clock, fly, links, sup = setup()
    sup.hold_limit_s = 20.0
    for name, link in links.items():
        link.be_at(fly.paths[name].state(0.0)[0][0], np.zeros(2))
    links["uav2"].telemetry.mode = COPTER_MODES["LOITER"]
    said = []
    sup.run(progress=said.append)
    assert said[-1].state is SupervisorState.HOLD_EXPIRED
    held = [s for s in said if s.state is SupervisorState.HOLDING]
    assert held and held[0].held_s < 0.5, "said when it began"
    assert len(held) <= 1 + 20.0 / 5.0 + 1, [round(s.held_s, 1) for s in held]


def test_the_separation_monitor_holds_before_two_vehicles_meet():
    """uav2 reports a velocity straight at uav1 (as a vehicle flying on after its targets
    stopped would): predicted within a second to come closer than d_min."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    tau = sup.fleet_clock.tau_s
    for _ in range(3):
        for name, link in links.items():
            p, v, _ = fly.paths[name].state(tau)
            link.be_at(p[0] + (np.array([0.0, -3.5]) if name == "uav2" else 0.0),
                       (0.0, -4.0) if name == "uav2" else v[0])
        clock.t += 0.1
        snap = sup.step()
    assert HoldReason.SEPARATION_RISK.value in snap.holds or HoldReason.TRACKING.value in snap.holds
    assert any(why == HoldReason.SEPARATION_RISK.value for _, why in sup.report.holds)


def test_operator_hold_and_resume():
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    sup.hold()
    snap = fly_steps(clock, fly, links, sup, 30)
    assert snap.rate == 0.0 and snap.state is SupervisorState.HOLDING
    sup.resume()
    snap = fly_steps(clock, fly, links, sup, 40)
    assert snap.rate == 1.0


def test_the_fleet_clock_never_runs_backwards_and_its_rate_changes_smoothly():
    """The rate's change is a vehicle's acceleration along its path, and its change a jerk: both
    bounded, for a hold as for a resume (an instant braking step made SITL overshoot 0.6 m)."""
    from gcs.fleet_clock import STOP

    fc = FleetClock()
    taus, rates, d_rates = [], [], []
    for k, target in enumerate([1.0] * 80 + [0.0] * 80 + [0.5] * 80 + [0.0] * 80):
        fc.advance(0.05, target, emergency=k >= 240)
        taus.append(fc.tau_s)
        rates.append(fc.rate)
        d_rates.append(fc.rate_per_s)
    assert all(b >= a for a, b in zip(taus, taus[1:]))
    assert rates[79] == 1.0 and rates[159] == 0.0 and rates[239] == 0.5 and rates[-1] == 0.0
    assert max(abs(d) for d in d_rates) <= STOP[0] + 1e-9
    assert max(abs(b - a) for a, b in zip(d_rates, d_rates[1:])) <= STOP[1] * 0.05 * 1.5 + 1e-9


def test_targets_are_sent_in_each_vehicles_own_local_frame():
    """ArduCopter drops the acceleration of SET_POSITION_TARGET_GLOBAL_INT: targets go as LOCAL_NED,
    relative to the vehicle's EKF origin, found from its global and local positions."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    link = links["uav2"]
    p = fly.paths["uav2"].state(sup.fleet_clock.tau_s)[0][0]
    lat, lon, _ = GEO.to_wgs84(np.asarray(p))
    east, north = GEO.map_to_enu(p - np.array([2.0, 1.0]))  # its EKF origin is at map (2, 1), 0.5 m above home
    link.telemetry.local_pairs = [(float(lat), float(lon), 3.0, float(north), float(east), -2.5)]
    sup.step()
    x, y, z = link.targets[-1][5:8]
    target = fly.paths["uav2"].state(sup.fleet_clock.tau_s)[0][0]
    e, n = GEO.map_to_enu(target - np.array([2.0, 1.0]))
    assert (x, y) == (float(n), float(e)) or np.allclose((x, y), (n, e), atol=1e-6)
    assert z == pytest.approx(0.5 - 3.0)


@pytest.mark.parametrize("lead_s", [0.0, 0.3])
def test_each_targets_acceleration_is_the_trajectorys_accel_lead_ahead(lead_s):
    """ArduCopter's attitude follows an acceleration with a lag: the feed-forward is taken
    ``accel_lead_s`` ahead (FlightSettings), position and velocity at tau itself."""
    clock, fly, links, _ = setup()
    sup = Supervisor(links, fly, GEO, {n: 3.0 for n in links}, GRID, 0.5, 0.15, 0.2, 10.0, clock=clock,
                     accel_lead_s=lead_s)
    fly_steps(clock, fly, links, sup, 5)  # speeding up from rest: the acceleration changes
    tau = sup.fleet_clock.tau_s
    assert sup.fleet_clock.rate == 1.0 and sup.fleet_clock.rate_per_s == 0.0
    (pos, vel, _), (_, _, acc) = fly.paths["uav1"].state(tau), fly.paths["uav1"].state(tau + lead_s)
    sent = links["uav1"].targets[-1]
    e, n = GEO.map_to_enu(pos[0])
    assert sent[5:7] == pytest.approx((n, e), abs=1e-6)
    ve, vn = GEO.map_to_enu(vel[0])
    assert sent[8:10] == pytest.approx((vn, ve), abs=1e-6)
    ae, an = GEO.map_to_enu(acc[0])
    assert sent[11:13] == pytest.approx((an, ae), abs=1e-6)
    assert abs(an) + abs(ae) > 0.05  # where the lead makes a difference


def test_the_demo_fleet_flown_within_centimetres_of_its_trajectories_ends_without_a_hold():
    """The supervisor benchmark's run (``gcs.bench.supervisor``): the 4-UAV demo fleet, planned as
    plan-and-upload plans it, every vehicle up to 3 cm off its trajectory at every step: no
    separation or obstacle risk is predicted, nobody is late, and the clock runs to the end."""
    from gcs.bench.supervisor import FLEETS, step_times_ms

    row = step_times_ms(FLEETS[0])
    assert row["vehicles"] == 4 and row["done"] and row["holds"] == 0
    assert row["steps"] < 200  # 16.8 s of plan at 10 steps a second, the clock at full rate throughout


def fly_steps_except(clock, fly, links, sup, n, silent=(), dt=0.1):
    """n steps; the vehicles in ``silent`` say nothing and get nothing (their link is dead both
    ways), the others track the fleet clock perfectly."""
    for name in silent:
        links[name].blocked = True
    snap = None
    for _ in range(n):
        tau = sup.fleet_clock.tau_s
        for name, link in links.items():
            if name not in silent:
                p, v, _ = fly.paths[name].state(tau)
                link.be_at(p[0], v[0] * sup.fleet_clock.rate)
        clock.t += dt
        snap = sup.step()
    return snap


@pytest.mark.parametrize("fly_on_s", [0.5, 0.8])
def test_a_silent_vehicle_stops_the_fleet_where_its_own_guid_timeout_stops_it(fly_on_s):
    """A vehicle whose link dies both ways flies on at its last target's velocity for GUID_TIMEOUT
    and stops there (ArduCopter). The others must stop at the same fleet time, not later (a 3 s
    outage broke d_min: the fleet used to hold 1.3 s after the silent vehicle had stopped) and
    not sooner: the clock keeps its rate until that tau, then stands still."""
    clock, fly, links, sup = setup()
    sup.fly_on_s = fly_on_s
    fly_steps(clock, fly, links, sup, 30)
    snap = fly_steps_except(clock, fly, links, sup, 20, silent=("uav2",))
    tau_last_position = sup._tau_at(links["uav2"].telemetry.fix[4])  # the fleet time of its last position
    assert snap.rate == 0.0 and HoldReason.SILENT.value in snap.holds
    expected = tau_last_position + fly_on_s + 0.05  # its last target: half a telemetry period later
    assert snap.tau_s == pytest.approx(expected, abs=0.06)
    assert any(why == HoldReason.SILENT.value for _, why in sup.report.holds)
    # it stays stopped while the vehicle is silent, and goes on once it is back where it stopped
    assert fly_steps_except(clock, fly, links, sup, 10, silent=("uav2",)).tau_s == snap.tau_s
    links["uav2"].blocked = False
    back = fly_steps(clock, fly, links, sup, 30)
    assert back.tau_s > snap.tau_s and not back.holds


def test_a_short_telemetry_gap_costs_nothing():
    """Two positions missed (0.2 s) while targets still go out: the vehicle is followed, not held."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    snap = fly_steps_except(clock, fly, links, sup, 2, silent=("uav2",))
    links["uav2"].blocked = False
    snap = fly_steps(clock, fly, links, sup, 5)
    assert snap.rate == 1.0 and not sup.report.holds


@pytest.mark.parametrize("stall_s", [0.3, 1.0])
def test_a_stalled_ground_station_stops_the_fleet_where_the_vehicles_stopped_themselves(stall_s):
    """The whole ground station stands still (SIGSTOP, a swapped-out process): no target goes out.
    Shorter than GUID_TIMEOUT, every vehicle flew on along its path and the clock carries on
    (then holds, for being late); longer, every vehicle stopped at its last target's tau +
    GUID_TIMEOUT, and that is where the clock stands: not at the tau the stall would give."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    tau_sent = sup.fleet_clock.tau_s
    clock.t += stall_s  # nothing happens in the stall: the next step comes late
    for name, link in links.items():
        p, v, _ = fly.paths[name].state(tau_sent + min(stall_s, sup.fly_on_s))
        link.be_at(p[0], v[0] if stall_s < sup.fly_on_s else (0.0, 0.0))
    snap = sup.step()
    if stall_s < sup.fly_on_s:
        assert snap.tau_s == pytest.approx(tau_sent + stall_s, abs=0.01)  # and it begins to slow
        later = fly_steps(clock, fly, links, sup, 5)
        assert not later.holds and LATE_RATE - 0.05 <= later.rate < 0.95  # slower, not stopped
    else:
        assert snap.rate == 0.0 and snap.tau_s == pytest.approx(tau_sent + sup.fly_on_s, abs=1e-6)
        assert HoldReason.GCS_STALLED.value in snap.holds
    assert sup.report.late_steps == 1 and sup.report.max_step_gap_s == pytest.approx(stall_s + 0.1, abs=0.11)


def test_a_ground_station_stalled_past_its_limit_ends_the_flight_to_land_everyone():
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 30)
    clock.t += sup.stall_land_s + 0.5  # real seconds: the ground station's own clock judges it
    snap = sup.step()
    assert snap.state is SupervisorState.STALLED and sup.report.stalled_s > sup.stall_land_s


def test_a_constant_latency_is_not_lateness():
    """0.3 s each way: positions come stamped with when they were taken (the link's TIMESYNC), and
    the targets are for the fleet time at which they arrive. A vehicle that follows what it gets
    is where the plan has it at every fleet time: the clock runs at full rate, no hold."""
    clock, fly, links, sup = setup()
    for link in links.values():
        link.one_way_s = 0.3
    sent = []  # (arrival time at the vehicle, the tau it was sent for)
    for _ in range(60):
        tau = sup.fleet_clock.tau_s
        for name, link in links.items():
            # what the vehicle flies now is the target that left one delay ago: tau now
            p, v, _ = fly.paths[name].state(tau)
            link.be_at(p[0], v[0] * sup.fleet_clock.rate)
        clock.t += 0.1
        snap = sup.step()
        sent.append((clock.t + 0.3, links["uav1"].last_target_sent[1][0]))
    assert snap.rate == 1.0 and not sup.report.holds
    # the target sent at t is for the tau the clock will have at t + 0.3
    ts, taus, _ = zip(*sup._history)
    arrivals = [(t_arr, tau) for t_arr, tau in sent if ts[0] <= t_arr <= ts[-1]]
    assert len(arrivals) > 20
    assert all(abs(np.interp(t, ts, taus) - tau) < 1e-6 for t, tau in arrivals)


def test_the_flight_time_counts_a_late_steps_gap():
    """A step 0.6 s after the one before covers 0.6 s of flight: the report's flight time is the
    vehicle time that passed, whatever the loop's lateness (it read 24 s for a 33 s flight)."""
    clock, fly, links, sup = setup()
    fly_steps(clock, fly, links, sup, 20)
    before = sup.report.vehicle_seconds
    fly_steps(clock, fly, links, sup, 1, dt=0.6)
    fly_steps(clock, fly, links, sup, 4)
    assert sup.report.vehicle_seconds - before == pytest.approx(0.6 + 0.4)
    assert sup.report.late_steps == 1
