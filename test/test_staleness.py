"""The stale-command rule (lct_ff.core.staleness): table-driven, batch = per-sample."""
import math

import numpy as np
import pytest

from lct_ff.core.staleness import (
    StaleCommandGuard,
    StalePolicy,
    command_age_s,
    is_stale,
    stale_mask,
)
from lct_ff.errors import LctFfError

MS = 1_000_000


@pytest.mark.parametrize('age_s, stale', [
    (0.0, False), (0.019999, False), (0.02, False), (0.020001, True), (2.6, True),
    (-0.001, False), (math.nan, True), (math.inf, True), (-math.inf, True),
])
def test_rule(age_s, stale):
    assert is_stale(age_s, 0.02) is stale


@pytest.mark.parametrize('value', [0.0, -0.01, math.nan, math.inf, 11.0, 'a'])
def test_bad_policy(value):
    with pytest.raises(LctFfError, match='max_command_age_s'):
        StalePolicy(value)


def test_guard_counts_and_batch_agrees():
    rng = np.random.default_rng(0)
    stamps = np.arange(1000, dtype=np.int64) * 5 * MS
    send = stamps + rng.integers(0, 60 * MS, 1000)
    g = StaleCommandGuard(StalePolicy(0.02))
    per = np.array([not g.check(int(a), int(b)) for a, b in zip(stamps, send)])
    assert np.array_equal(per, stale_mask(stamps, send, 0.02))
    assert g.n_withheld == per.sum() and g.n_sent == 1000 - per.sum()
    assert 0 < g.n_withheld < 1000
    assert g.max_age_sent_s <= 0.02
    assert g.summary()['stale_commands_withheld'] == g.n_withheld
    assert command_age_s(0, 2_600 * MS) == pytest.approx(2.6)
