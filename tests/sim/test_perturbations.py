"""Perturbation validation, presets and the seeded sampling distribution."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from lerobot_contactguard.sim.perturbations import (
    PERTURBATION_PRESETS,
    Perturbation,
    PerturbationDistribution,
    get_perturbation,
)


def test_sampling_is_deterministic_per_seed_and_mixes_modes():
    dist = PerturbationDistribution()
    draws = [dist.sample(np.random.default_rng(s)) for s in range(300)]
    again = [dist.sample(np.random.default_rng(s)) for s in range(300)]
    assert draws == again
    modes = Counter(mode for mode, _ in draws)
    assert set(modes) == set(dist.mode_weights)
    assert 0.25 < modes["nominal"] / 300 < 0.47  # weight 0.36
    weak = [p for mode, p in draws if mode == "weak"]
    assert all(0.42 <= p.grip <= 0.45 for p in weak)
    lateral = [p for mode, p in draws if mode == "lateral"]
    assert all(abs(p.lateral_offset) > 0.01 for p in lateral)


def test_round_trip_and_presets():
    pert = Perturbation(lateral_offset=0.01, close_shift=-3, grip=0.2)
    assert Perturbation.from_dict(pert.to_dict()) == pert
    assert get_perturbation("none") == Perturbation()
    assert set(PERTURBATION_PRESETS) >= {"none", "close_far_early"}


def test_bad_perturbations_are_named():
    with pytest.raises(ValueError, match=r"Unknown perturbation 'wobble'; expected one of"):
        get_perturbation("wobble")
    with pytest.raises(ValueError, match=r"Unknown perturbation field\(s\) \['spin'\]"):
        Perturbation.from_dict({"spin": 1.0})
    with pytest.raises(ValueError, match="yaw=120"):
        Perturbation(yaw=120)
    with pytest.raises(ValueError, match=r"grip=0\.8"):
        Perturbation(grip=0.8)
    with pytest.raises(ValueError, match=r"Unknown perturbation mode\(s\) \['teleport'\]"):
        PerturbationDistribution(mode_weights={"nominal": 1.0, "teleport": 1.0})
    with pytest.raises(ValueError, match="lateral_range"):
        PerturbationDistribution(lateral_range=(0.05, 0.01))
