"""Generator throughput measurement for the benchmark script."""

from __future__ import annotations

import pytest

from lerobot_contactguard.sim.benchmark import measure_generation_throughput


@pytest.mark.slow
def test_measure_generation_throughput_counts_written_frames():
    result = measure_generation_throughput(n_episodes=1, workers=1, image_size=24)
    assert result["episodes"] == 1 and result["cameras"] == 3 and result["fps"] == 25
    assert 60 <= result["frames"] <= 120  # one episode: approach, descend, close, lift, hold at 25 Hz
    assert result["frames_per_s"] == pytest.approx(result["frames"] / result["seconds"], rel=0.05)
    with pytest.raises(ValueError, match="n_episodes=0"):
        measure_generation_throughput(n_episodes=0)
