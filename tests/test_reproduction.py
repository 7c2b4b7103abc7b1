"""Reproduction mode: the paper scenarios give the signals they gave when the baseline
was stored (tests/reproduction.py --write), whatever the defaults of new configurations.

Same build, same machine class: the comparison allows 1e-9 relative (round-off of a
different libm), far below anything a changed default or a changed law would move.
"""
import numpy as np
import pytest

from reproduction import DATA, table


@pytest.fixture(scope="module")
def fresh():
    return table()


def test_every_stored_signal_reproduced(fresh):
    stored = np.load(DATA)
    assert set(stored.files) <= set(fresh), sorted(set(stored.files) - set(fresh))[:10]
    bad = []
    for key in stored.files:
        a, b = stored[key], fresh[key]
        if a.shape != b.shape or not np.allclose(b, a, rtol=1e-9, atol=1e-12, equal_nan=True):
            bad.append(key)
    assert not bad, f"{len(bad)} signals changed, e.g. {bad[:8]}"
    assert len(stored.files) > 400   # every run of the four paper scenarios
