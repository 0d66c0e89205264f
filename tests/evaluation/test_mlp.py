import numpy as np
import pytest
import torch
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.mlp import DirectMLP, MLPSweepConfig, make_mlp, train_early_stopped


def test_direct_mlp_learns_a_separable_signal(make_latents):
    cfg = MLPSweepConfig(hidden_sizes=[16], dropouts=[0.0, 0.2], weight_decays=[1e-3], max_epochs=40)
    mlp = DirectMLP(n_hidden_layers=2, cfg=cfg).fit(*make_latents(240, 8, 1.5, seed=0))
    assert mlp.selected["dropout"] in (0.0, 0.2) and mlp.selected["hidden"] == 16
    x_test, y_test = make_latents(100, 8, 1.5, seed=2)
    p = mlp.predict_proba(x_test)
    assert p.shape == (100,) and np.all((p >= 0) & (p <= 1))
    assert roc_auc_score(y_test, p) > 0.85


def test_early_stopping_restores_the_best_validation_weights(make_latents):
    x, y = make_latents(60, 6, 1.0, seed=3)
    x_val, y_val = make_latents(30, 6, 1.0, seed=4)
    torch.manual_seed(0)
    model = make_mlp(6, 8, 1, 0.0)
    data = (
        torch.tensor(x, dtype=torch.float32),
        torch.tensor(y, dtype=torch.float32),
        torch.tensor(x_val, dtype=torch.float32),
        y_val,
    )
    best = train_early_stopped(model, data, 1e-4, MLPSweepConfig(max_epochs=200, patience=5))
    model.eval()
    with torch.no_grad():
        restored = roc_auc_score(y_val, model(data[2]).squeeze(-1).numpy())
    assert restored == pytest.approx(best)


def test_mlp_width_and_depth():
    small, large = make_mlp(10, 32, 1, 0.5), make_mlp(10, 32, 2, 0.5)
    assert sum(isinstance(m, torch.nn.Linear) for m in small) == 2
    assert sum(isinstance(m, torch.nn.Linear) for m in large) == 3
    assert large(torch.zeros(4, 10)).shape == (4, 1)


def test_cheap_sweep_is_a_single_point():
    cfg = MLPSweepConfig.cheap()
    assert len(cfg.hidden_sizes) * len(cfg.dropouts) * len(cfg.weight_decays) == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dropouts": [1.0]}, "dropouts"),
        ({"hidden_sizes": []}, "hidden_sizes"),
        ({"weight_decays": [-1.0]}, "weight_decays"),
        ({"val_fraction": 0.0}, "val_fraction"),
    ],
)
def test_sweep_config_names_the_bad_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MLPSweepConfig(**kwargs)


def test_depth_other_than_small_or_large_is_rejected():
    with pytest.raises(ValueError, match="n_hidden_layers"):
        DirectMLP(n_hidden_layers=3)
