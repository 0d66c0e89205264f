import pytest

from lerobot_contactguard.evaluation.baselines import BaselineConfig, baseline_methods
from lerobot_contactguard.evaluation.detectors import RNDDetector
from lerobot_contactguard.evaluation.mlp import DirectMLP, MLPSweepConfig
from lerobot_contactguard.probe import FailureProbe, ProbeConfig


def test_every_enabled_row_in_table_order(world_model_factory):
    guard_probe = ProbeConfig(C_grid=[0.1, 1.0])
    methods = baseline_methods(BaselineConfig(), world_model_factory(), guard_probe)
    names = [m.name for m in methods]
    assert names == [
        "Current latent",
        "Current latent + chunk step size",
        "Direct-linear",
        "Direct-MLP small",
        "Direct-MLP large",
        "RND (success-only)",
        "Future latent (oracle: reads z_{t+K})",
    ]
    small, large = (m.make_scorer() for m in methods[3:5])
    assert isinstance(small, DirectMLP) and (small.n_hidden_layers, large.n_hidden_layers) == (1, 2)
    assert small.cfg.hidden_sizes == [32, 64, 128] and small.cfg.patience == 20 and small.cfg.lr == 1e-3
    assert isinstance(methods[5].make_scorer(), RNDDetector)
    assert all(m.trained for m in methods)
    probes = [m.make_scorer() for m in (methods[0], methods[1], methods[2], methods[6])]
    assert all(isinstance(p, FailureProbe) and p.config == guard_probe for p in probes)  # fit as the guard's


def test_cheap_sweep_replaces_the_paper_grid(world_model_factory):
    cfg = BaselineConfig(
        oracle=False,
        current_latent=False,
        chunk_step_size=False,
        direct_linear=False,
        rnd=False,
        mlp_cheap=True,
    )
    assert cfg.mlp == MLPSweepConfig.cheap()
    assert [m.name for m in baseline_methods(cfg, world_model_factory(), ProbeConfig())] == [
        "Direct-MLP small",
        "Direct-MLP large",
    ]


def test_bad_baseline_options_are_named(tmp_path):
    with pytest.raises(ValueError, match="rnd_latent"):
        BaselineConfig(rnd_latent="future")
    with pytest.raises(FileNotFoundError, match="single_view_world_model"):
        BaselineConfig(single_view_world_model=tmp_path / "missing")
