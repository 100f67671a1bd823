"""The validation's shortcuts give the answers of the numpy calls they replace."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.imu.io import percentile_99_below


def _cases(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for n in (1, 2, 3, 99, 100, 101, 150, 1000, 60_001):
        for share_above in (0.0, 0.005, 0.0099, 0.01, 0.0101, 0.011, 0.02, 0.5):
            v = rng.uniform(0.0, 7.99, n)
            k = round(share_above * n)
            v[:k] = rng.choice([8.0, np.nextafter(8.0, 9.0), 8.0 * (1 + 1e-9), 8.5, 900.0], k)
            rng.shuffle(v)
            out.append(v)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_percentile_shortcut_matches_numpy(seed: int) -> None:
    for v in _cases(seed):
        assert percentile_99_below(v, 8.0) == (float(np.percentile(v, 99)) < 8.0), v.size


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.lists(
        st.one_of(
            st.floats(0.0, 20.0),
            st.sampled_from([8.0, np.nextafter(8.0, 0.0), np.nextafter(8.0, 9.0), 1e300]),
        ),
        min_size=1,
        max_size=400,
    )
)
def test_fuzzed_percentile_shortcut_matches_numpy(values: list[float]) -> None:
    v = np.array(values)
    assert percentile_99_below(v, 8.0) == (float(np.percentile(v, 99)) < 8.0)
