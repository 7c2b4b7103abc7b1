"""The periodic scheduler: drift-free deadlines, overrun accounting, measured jitter."""
import logging
import random
import time

import pytest

from quadadrc.runtime.scheduler import PeriodicScheduler, RingBuffer


class FakeClock:
    """A clock that only moves when slept on (plus an optional tick per read)."""

    def __init__(self, t0=1000.0, per_read_s=0.0):
        self.t = t0
        self.per_read_s = per_read_s

    def __call__(self):
        self.t += self.per_read_s
        return self.t

    def sleep(self, dt):
        assert dt >= 0
        self.t += dt


def test_no_drift_over_1e5_ticks_with_random_oversleep():
    """Given sleeps that overshoot by up to 0.2 ms at random, when 10^5 ticks run,
    then deadline k is exactly start + k·period and no tick is late."""
    rng = random.Random(1)
    clk = FakeClock(per_read_s=1e-5)

    def sloppy_sleep(dt):
        clk.sleep(dt + rng.uniform(0.0, 2e-4))

    period = 0.005
    s = PeriodicScheduler(period, clock=clk, sleep=sloppy_sleep, busy_wait_s=3e-4, log_every_s=None)
    s.start()
    start = s.anchor_s
    n = 100_000
    for _ in range(n):
        tick = s.wait_next()
        clk.sleep(1e-4)  # the iteration's work
        s.end_iteration()
    assert tick.index == n - 1
    assert tick.deadline_s == start + (n - 1) * period  # computed, not accumulated
    assert s.late_count == 0 and s.reanchors == 0
    st = s.stats()
    assert st.lateness_p99_s <= 2e-5         # the spin absorbs the oversleep
    assert st.compute_p50_s == pytest.approx(1e-4, abs=1e-5)
    # wall time elapsed matches n periods: no drift
    assert clk.t - start == pytest.approx((n - 1) * period + 1e-4, abs=5e-5)


def test_accumulated_sleep_would_drift_but_the_grid_does_not():
    """The error of one late tick does not propagate to the next deadlines."""
    clk = FakeClock()
    s = PeriodicScheduler(0.01, clock=clk, sleep=clk.sleep, busy_wait_s=0.0, log_every_s=None)
    s.start()
    s.wait_next()
    clk.sleep(0.013)                     # overrun by 3 ms (< re-anchor threshold 40 ms)
    t1 = s.wait_next()                   # late: runs at once
    assert t1.late and not t1.reanchored
    assert t1.lateness_s == pytest.approx(0.003)
    t2 = s.wait_next()                   # back on the grid
    assert not t2.late
    assert t2.deadline_s == pytest.approx(s.anchor_s + 0.02)
    assert t2.wake_s == pytest.approx(t2.deadline_s)


def test_overrun_accounting_and_reanchor(caplog):
    """Given a stall longer than reanchor_after_s, the missed deadlines are skipped and
    counted and the grid restarts at the wake time; a shorter stall is caught up."""
    clk = FakeClock()
    s = PeriodicScheduler(0.005, clock=clk, sleep=clk.sleep, busy_wait_s=0.0, reanchor_after_s=0.012,
                          log_every_s=None)
    s.start()
    s.wait_next()
    clk.sleep(0.011)                       # deadline 1 missed by 6 ms: caught up
    a = s.wait_next()
    b = s.wait_next()                      # deadline 2 at 10 ms, now 11 ms: late by 1 ms
    assert a.late and b.late and not a.reanchored and not b.reanchored
    assert s.reanchors == 0 and s.late_count == 2
    with caplog.at_level(logging.WARNING):
        clk.sleep(0.1)                     # a 100 ms stall
        c = s.wait_next()
    assert c.reanchored and s.reanchors == 1
    assert s.skipped_deadlines >= 19
    assert s.anchor_s == pytest.approx(c.wake_s)
    d = s.wait_next()
    assert not d.late and d.deadline_s == pytest.approx(c.wake_s + 0.005)
    assert "re-anchored" in caplog.text
    assert s.stats().late == 3


def test_period_error_is_measured():
    clk = FakeClock()
    s = PeriodicScheduler(0.005, clock=clk, sleep=clk.sleep, busy_wait_s=0.0, log_every_s=None)
    s.start()
    s.wait_next()
    clk.sleep(0.007)
    s.wait_next()            # 2 ms late → period 7 ms
    t = s.wait_next()        # back at 10 ms → period 3 ms
    assert t.period_error_s == pytest.approx(-0.002)
    vals = s.period_error.values()
    assert vals.tolist() == pytest.approx([0.002, -0.002])


def test_ring_buffer_percentiles_and_wrap():
    r = RingBuffer(4)
    for v in range(10):
        r.append(float(v))
    assert r.values().tolist() == [6.0, 7.0, 8.0, 9.0]
    assert r.percentile(50) == pytest.approx(7.5)
    assert r.max() == 9.0
    assert len(RingBuffer(3)) == 0


def test_real_time_jitter_is_measured_and_logged(caplog):
    """One short real-time run at 200 Hz: jitter is reported, not asserted tightly."""
    s = PeriodicScheduler(0.005, log_every_s=0.25)
    with caplog.at_level(logging.INFO, logger="quadadrc.runtime.scheduler"):
        t0 = time.monotonic()
        st = s.run(lambda tick: None, max_iterations=200)
        elapsed = time.monotonic() - t0
    logging.getLogger(__name__).info("real-time 200 Hz: %s", st.describe())
    print("\nreal-time scheduler, 200 Hz, 200 iterations:", st.describe())
    assert st.iterations == 200
    assert 0.9 < elapsed < 3.0                      # ~1 s; generous on a loaded machine
    assert st.period_error_p50_s < 2e-3             # loose: a loaded 2-core CI box
    assert "timing:" in caplog.text
