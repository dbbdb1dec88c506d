"""A position's time is when the vehicle took it, not when it arrived (``gcs.link.SampleTimes``)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs import link as link_module
from gcs.link import RoundTrips, SampleTimes, Telemetry, VehicleLink


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), rate=st.sampled_from([1.0, 5.0]), base_delay=st.floats(0.001, 0.2))
def test_a_sample_s_time_takes_out_the_delay_beyond_the_least_delayed_message(seed, rate, base_delay):
    """Samples every 0.1 s of vehicle time (``rate`` vehicle seconds per second), each delayed by
    the link's own latency plus up to 0.3 s of queueing; one in five arrives with no queueing."""
    rng = np.random.default_rng(seed)
    times = SampleTimes()
    boot0, mono0 = 100.0, 5000.0
    for k in range(200):
        boot = boot0 + 0.1 * k
        taken = mono0 + (boot - boot0) / rate
        queued = 0.0 if k % 5 == 0 else float(rng.uniform(0.0, 0.3))
        arrival = taken + base_delay + queued
        stamp = times.sampled_at(arrival, boot, rate)
        assert stamp <= arrival
        if k >= 5:  # one unqueued message is in the window: only the link's latency is left
            assert stamp == pytest.approx(taken + base_delay, abs=1e-9)


def test_a_shift_is_at_most_half_a_second_and_a_reboot_starts_over():
    times = SampleTimes()
    assert times.sampled_at(10.0, 50.0) == 10.0
    # two seconds late in a row (a link that stalled): shifted by the cap, no more
    assert times.sampled_at(12.1, 50.1) == pytest.approx(12.1 - SampleTimes.MAX_SHIFT_S)
    # after a reboot the vehicle's clock starts again from 0: the old samples say nothing
    times.reset()
    assert times.sampled_at(20.0, 0.5) == 20.0
    assert times.sampled_at(20.1, 0.6) == pytest.approx(20.1)


def test_the_link_stamps_a_position_with_when_the_vehicle_took_it(monkeypatch):
    link = VehicleLink.__new__(VehicleLink)
    link.telemetry, link._seen, link._rebooted_at = Telemetry(), {}, None
    link._sample_times, link.clock_rate, link.round_trips = SampleTimes(), 1.0, RoundTrips()
    now = {"t": 1000.0}
    monkeypatch.setattr(link_module.time, "monotonic", lambda: now["t"])

    def arrive(boot_ms: int, delay_s: float, booted_at: float = 1000.0):
        now["t"] = booted_at + boot_ms / 1000.0 + delay_s
        link._cache(mav.MAVLink_global_position_int_message(boot_ms, 473977420, 85455940, 488000, 0, 0, 0, 0, 65535))

    arrive(2000, 0.01)
    arrive(2100, 0.13)  # held up 0.12 s more than the one before
    assert link.telemetry.position_at == pytest.approx(1000.0 + 2.1 + 0.01)
    assert link.telemetry.fix[4] == link.telemetry.position_at
    # a reboot: the vehicle's clock went back, the stamps start over from the arrivals
    arrive(500, 0.2, booted_at=1010.0)
    assert link.telemetry.reboots == 1
    assert link.telemetry.position_at == pytest.approx(now["t"])


def test_a_constant_latency_measured_by_timesync_is_not_read_as_lateness(monkeypatch):
    """A radio link with 0.3 s each way: every position arrives 0.3 s after the vehicle took it.
    The least delayed message alone cannot tell latency from a clock offset; the TIMESYNC round
    trip can, and the position is stamped with when it was taken (not 0.3 s late: 0.3 m behind
    at 1 m/s, more than the supervisor's half-margin)."""
    link = VehicleLink.__new__(VehicleLink)
    link.telemetry, link._seen, link._rebooted_at = Telemetry(), {}, None
    link._sample_times, link.clock_rate, link.round_trips = SampleTimes(), 1.0, RoundTrips()
    now = {"t": 1000.0}
    monkeypatch.setattr(link_module.time, "monotonic", lambda: now["t"])
    monkeypatch.setattr(link_module.time, "monotonic_ns", lambda: int(now["t"] * 1e9))
    sent_ns = int(now["t"] * 1e9)
    now["t"] += 0.6 + 0.04  # the answer: 0.6 s round trip, once 0.04 s of queueing on top
    link._cache(mav.MAVLink_timesync_message(123456789, sent_ns))
    sent_ns = int(now["t"] * 1e9)
    now["t"] += 0.6
    link._cache(mav.MAVLink_timesync_message(123456789, sent_ns))
    assert link.round_trips.one_way_s == pytest.approx(0.3)
    for boot_ms in (5000, 5100, 5200):
        now["t"] = 1000.0 + boot_ms / 1000.0 + 0.3
        link._cache(mav.MAVLink_global_position_int_message(boot_ms, 473977420, 85455940, 488000, 0, 0, 0, 0, 65535))
    assert link.telemetry.position_at == pytest.approx(1000.0 + 5.2)
