"""measure_latency: the per-tick encoding and the per-decision rollout + probe, timed on a tiny real guard."""

import numpy as np
import pytest
from helpers.tiny_guard import chunk, frames

from lerobot_contactguard.guard import measure_latency


def test_measure_latency_times_encoding_and_decision(guard):
    obs = frames(np.random.default_rng(7))[0]
    result = measure_latency(guard, obs, chunk("failure"), repeats=3, warmup=1)
    assert result["repeats"] == 3
    for name in ("encode", "decision"):
        assert 0 < result[f"{name}_ms_median"] <= result[f"{name}_ms_max"]
    with pytest.raises(ValueError, match="needs a chunk the guard scores"):
        measure_latency(guard, obs, chunk("failure", closure=None), repeats=1, warmup=0)
    assert guard.summary()["decisions"] == 5 and not guard._history  # 4 timed + 1 refused; reset after
