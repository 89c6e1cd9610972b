"""The r1/r2 terms with hand-computed values."""

import pytest

from rlformulate.envs.matb.rewards import comm_timeout_term


@pytest.mark.parametrize(("elapsed", "radio_ok", "freq_ok", "expected"), [
    (12.0, 0.0, 0.0, -4.0),  # ignored prompt, 4 s past the 8 s grace: the full penalty (the literal paper formula: 0)
    (12.0, 1.0, 0.0, -2.0),  # radio selected, frequency not yet tuned: half
    (12.0, 1.0, 1.0, 0.0),  # set, not yet confirmed: nothing missing (literal formula: -4)
    (5.0, 0.0, 0.0, 0.0),  # inside the grace period
    (None, 1.0, 1.0, 0.0),  # no prompt pending
])
def test_comm_timeout_penalises_what_is_still_missing(elapsed, radio_ok, freq_ok, expected):
    assert comm_timeout_term(elapsed, radio_ok, freq_ok) == pytest.approx(expected)
