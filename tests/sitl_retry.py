"""Flying a SITL test again when the host, not the code, failed it (shared by the SITL tests)."""
from __future__ import annotations

import functools

import pytest

from quadadrc.runtime.flightlog import FlightLogError
from quadadrc.sitl.flight import SitlHostError


def once_more_on_a_slow_host(test, attempts: int = 3):
    """SITL runs on the host's clock: on this shared 2-core machine a firmware now and then
    stalls for 100-700 ms (its motors 0.3 s behind the throttle in flight, or preflight
    refusing it: "the newest applied one was 680 ms old") and the flight fails for that
    alone. The test is flown again in a fresh directory (``tmp_path / "flightK"``), up to
    ``attempts`` flights in all; a regression fails every one (each failure is printed).

    :class:`~quadadrc.sitl.flight.SitlFlight` checks the firmware itself before and after
    each flight with our controller not flying (restarting a lagging start up to three
    times; :class:`~quadadrc.sitl.flight.SitlHostError` when it stays late, or when ``fly``'s
    own preflight refuses it for the setpoint rate). When *every*
    attempt ends that way the host cannot run the firmware in real time and the test is
    skipped with the measurements, as it is without root; any attempt that flew on a
    healthy firmware and failed makes the test fail with that failure. After a test skipped
    that way, the next one gets a single attempt until one finds the firmware healthy (a
    host that lags lags for minutes: three more attempts would only cost time)."""
    @functools.wraps(test)
    def run(*args, tmp_path, **kw):
        host, real = [], []
        tries = 1 if _host_lagged["skipped"] else attempts
        for k in range(tries):
            try:
                result = test(*args, tmp_path=tmp_path / f"flight{k + 1}", **kw)
                _host_lagged["skipped"] = 0
                return result
            except SitlHostError as failure:
                host.append(failure)
                print(f"\nSITL flight {k + 1} of {tries}: the firmware lagged: "
                      f"{str(failure).splitlines()[0][:300]}")
            except (AssertionError, FlightLogError) as failure:
                real.append(failure)
                print(f"\nSITL flight {k + 1} of {tries} failed: {str(failure).splitlines()[0][:300]}")
        if real:
            _host_lagged["skipped"] = 0
            raise real[-1]
        _host_lagged["skipped"] += 1
        pytest.skip(f"this host cannot run Betaflight SITL in real time (all {tries} attempts, our "
                    f"controller not flying): " + " | ".join(h.checks[-1][:200] for h in host if h.checks))
    return run


#: Tests skipped in a row because the firmware lagged on every attempt (this session).
_host_lagged = {"skipped": 0}
