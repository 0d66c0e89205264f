import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.held_out import ThresholdConfig, fit_threshold_score
from lerobot_contactguard.probe import FailureProbe, select_threshold


def test_fit_on_train_threshold_on_val_score_test(latent_splits):
    x = {s: v[0] for s, v in latent_splits.items()}
    y = {s: v[1] for s, v in latent_splits.items()}
    probe = FailureProbe()
    scores, tau = fit_threshold_score(probe, x, y, ThresholdConfig())
    assert scores.shape == (60,) and roc_auc_score(y["test"], scores) > 0.9
    assert tau == probe.tau
    # the threshold is the rule on the validation split's scores, not on the test split's
    refit = FailureProbe().fit(x["train"], y["train"])
    assert tau == select_threshold(y["val"], refit.predict_proba(x["val"]), "youden")
    assert tau != select_threshold(y["test"], scores, "youden")


def test_far_threshold_respects_its_budget_on_validation(latent_splits):
    x = {s: v[0] for s, v in latent_splits.items()}
    y = {s: v[1] for s, v in latent_splits.items()}
    probe = FailureProbe()
    fit_threshold_score(probe, x, y, ThresholdConfig("far", 0.05))
    val_p = probe.predict_proba(x["val"])
    assert np.mean(val_p[y["val"] == 0] > probe.tau) <= 0.05


def test_a_single_class_validation_split_is_named(latent_splits):
    x = {s: v[0] for s, v in latent_splits.items()}
    y = {s: v[1] for s, v in latent_splits.items()}
    y["val"] = np.zeros_like(y["val"])
    with pytest.raises(ValueError, match="validation split: all 40 attempts are successes"):
        fit_threshold_score(FailureProbe(), x, y, ThresholdConfig())


@pytest.mark.parametrize(
    ("kwargs", "match"), [({"method": "median"}, "median"), ({"target_far": 1.5}, "1.5")]
)
def test_threshold_config_names_the_bad_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ThresholdConfig(**kwargs)


def test_pooled_episode_groups_keep_splits_apart_and_their_folds():
    from types import SimpleNamespace

    from lerobot_contactguard.evaluation.cross_validation import CVConfig, fold_splitter
    from lerobot_contactguard.evaluation.held_out import episode_offsets, pooled_episode_groups

    rng = np.random.default_rng(0)
    parts = [SimpleNamespace(episode_index=np.sort(rng.integers(0, 30, 60))) for _ in range(3)]
    groups = pooled_episode_groups(parts)
    assert episode_offsets(parts).tolist() == [0, parts[0].episode_index.max() + 1, groups[119] + 1]
    # the same episode index in two parts is two groups; each part's groups follow the previous part's
    per_part = [set(groups[i * 60 : (i + 1) * 60]) for i in range(3)]
    assert not (per_part[0] & per_part[1]) and max(per_part[0]) < min(per_part[1]) < min(per_part[2])
    assert len(set(groups)) == sum(len(set(p.episode_index)) for p in parts)
    # grouped folds depend on the groups' order only: far-apart offsets give the same folds
    y = rng.integers(0, 2, len(groups))
    spaced = np.concatenate([i * 1_000_000 + p.episode_index for i, p in enumerate(parts)])
    splitter = fold_splitter(CVConfig(), 3)
    for (a, _), (b, _) in zip(
        splitter.split(groups, y, groups), splitter.split(spaced, y, spaced), strict=True
    ):
        assert a.tolist() == b.tolist()
