import dataclasses

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.ablations import AblationConfig
from lerobot_contactguard.evaluation.baselines import BaselineConfig
from lerobot_contactguard.evaluation.cross_validation import CVConfig, out_of_fold_scores, per_seed_auc
from lerobot_contactguard.evaluation.evaluate import EvaluationConfig, WorldModelVariant, evaluate_guard
from lerobot_contactguard.evaluation.held_out import NotRun, Splits
from lerobot_contactguard.evaluation.out_of_fold import ForecastChosenCProbe
from lerobot_contactguard.probe import FailureProbe, ProbeConfig

CFG = EvaluationConfig(
    baselines=BaselineConfig(chunk_step_size=False, direct_linear=False, direct_mlp=False, rnd=False),
    ablations=AblationConfig(enabled=False, counterfactual=False),
    cv=CVConfig(enabled=False),
)


def _splits(attempt_factory, fingerprint, sizes=(40, 20, 30)):
    out = {}
    for seed, (name, n) in enumerate(zip(("train", "val", "test"), sizes, strict=True)):
        rng = np.random.default_rng(seed)
        context = rng.normal(size=(n, 3, 16))
        labels = (context[:, -1, 0] > 0).astype(int)
        out[name] = attempt_factory(context, rng.normal(size=(n, 5, 4)), labels, np.arange(n), fingerprint)
    return Splits(**out)


def _probe(wm, splits):
    probe = FailureProbe().fit(splits.train.predicted_latent(wm), splits.train.labels)
    probe.choose_threshold(splits.val.predicted_latent(wm), splits.val.labels)
    return probe


def test_attempts_encoded_by_another_world_model_are_refused(world_model_factory, attempt_factory):
    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint())
    probe = _probe(wm, splits)
    foreign = dataclasses.replace(splits, val=_splits(attempt_factory, "f" * 64).val)
    with pytest.raises(ValueError, match="the val attempts were encoded by world model ffff"):
        evaluate_guard(wm, probe, foreign, CFG)


def test_a_test_split_of_one_class_is_refused(world_model_factory, attempt_factory):
    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint())
    probe = _probe(wm, splits)
    test = splits.test
    one_class = dataclasses.replace(splits, test=dataclasses.replace(test, labels=np.ones_like(test.labels)))
    with pytest.raises(ValueError, match="the test split: all 30 attempts are failures"):
        evaluate_guard(wm, probe, one_class, CFG)


def test_world_model_variants_run_on_their_own_encodings_or_report_why_not(
    world_model_factory, attempt_factory
):
    wm, other = world_model_factory(seed=0), world_model_factory(seed=1)
    splits = _splits(attempt_factory, wm.fingerprint())
    probe = _probe(wm, splits)
    other_splits = _splits(attempt_factory, other.fingerprint())  # same attempts, the other model's encodings
    variants = [
        WorldModelVariant("World model, single view", other, other_splits),
        WorldModelVariant("World model + state", reason="no checkpoint given"),
    ]
    res = evaluate_guard(wm, probe, splits, CFG, variants)
    names = [r.name for r in res.held_out]
    assert names == [
        "ContactGuard",
        "Current latent",
        "Future latent (oracle: reads z_{t+K})",
        "World model, single view",
        "World model + state",
    ]
    oracle = res.held_out[2]  # these attempts were encoded without their future frames: the oracle says so
    assert isinstance(oracle, NotRun) and "without their future frames" in oracle.reason
    assert isinstance(res.held_out[4], NotRun) and res.held_out[4].reason == "no checkpoint given"
    assert 0.0 <= res.find("World model, single view").metrics.auc <= 1.0
    shifted = dataclasses.replace(other_splits, test=other_splits.test.select(np.arange(1, 30)))
    with pytest.raises(ValueError, match="its test attempts differ"):
        evaluate_guard(
            wm, probe, splits, CFG, [WorldModelVariant("World model, single view", other, shifted)]
        )


def test_the_guard_is_scored_with_its_saved_tau(world_model_factory, attempt_factory):
    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint())
    probe = _probe(wm, splits)
    probe.tau = 0.123
    res = evaluate_guard(wm, probe, splits, CFG, variants=[])
    guard = res.find("ContactGuard")
    assert guard.metrics.tau == 0.123
    assert guard.metrics.tp + guard.metrics.fp == int(
        np.sum(probe.predict_proba(splits.test.predicted_latent(wm)) > 0.123)
    )


def test_what_cannot_run_is_reported_not_raised(world_model_factory, attempt_factory):
    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint())
    probe = _probe(wm, splits)
    one_episode = dataclasses.replace(splits.test, episode_index=np.zeros(30, dtype=np.int64))
    cfg = dataclasses.replace(
        CFG,
        ablations=AblationConfig(variants=["shuffled", "zero"], counterfactual=False),
        cv=CVConfig(n_folds=60),
    )
    res = evaluate_guard(wm, probe, dataclasses.replace(splits, test=one_episode), cfg, variants=[])
    assert (
        isinstance(res.ablations["shuffled"], NotRun) and "at most half" in res.ablations["shuffled"].reason
    )
    assert 0.0 <= res.ablations["zero"].metrics.auc <= 1.0
    assert res.cv == [] and any("cross-validation not run: 60 folds" in note for note in res.notes)


def test_cv_reports_the_auc_within_each_cause(world_model_factory, attempt_factory):
    """Attempts of cause "decided" fail exactly when their current latent is shifted, those of "coin" at
    random: Current latent reads the first cause and not the second, and the report says so."""
    from lerobot_contactguard.evaluation.report import render_markdown

    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint(), sizes=(60, 30, 40))
    parts = {}
    for seed, (name, part) in enumerate(splits.present().items()):
        n = len(part)
        cause = np.array(["decided", "coin"] * (n // 2), dtype=object)
        coin = np.random.default_rng(10 + seed).random(n) < 0.5
        labels = np.where(cause == "decided", part.labels, coin).astype(np.int64)
        context = part.context.copy()  # (N, C, D): the decided outcome stands out in z_t
        context[cause == "decided", -1, :2] += 3.0 * (2 * labels[cause == "decided", None] - 1)
        parts[name] = dataclasses.replace(part, context=context, labels=labels, cause=cause)
    splits = Splits(**parts)
    cfg = dataclasses.replace(CFG, cv=CVConfig(seeds=[0, 1], n_folds=3, n_bootstrap=100))
    res = evaluate_guard(wm, _probe(wm, splits), splits, cfg, variants=[])
    per = res.cv_per_cause["Current latent"]
    assert per["decided"]["auc"] > 0.85 and abs(per["coin"]["auc"] - 0.5) < 0.2
    assert per["decided"]["attempts"] == per["coin"]["attempts"] == 65
    assert set(res.cv_per_cause) == {r.name for r in res.cv}
    report = render_markdown(res, {})
    assert "## Which causes each method reads" in report and "| decided (" in report

    no_cause = Splits(**{name: dataclasses.replace(p, cause=None) for name, p in parts.items()})
    res = evaluate_guard(wm, _probe(wm, no_cause), no_cause, cfg, variants=[])
    assert res.cv_per_cause == {} and "Which causes" not in render_markdown(res, {})


def test_a_split_whose_futures_the_world_model_reproduces_is_flagged_as_memorised(
    world_model_factory, attempt_factory
):
    """Train attempts whose recorded futures are the world model's own rollouts (it "learned" them) read as
    memorised against test attempts with other futures, and the report's CV section warns; with the same kind
    of futures in every split nothing is flagged."""
    import torch

    from lerobot_contactguard.evaluation.report import render_markdown

    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint(), sizes=(40, 20, 30))

    def with_future(part, exact: bool, seed: int):
        with torch.no_grad():
            rollout = wm.rollout(torch.from_numpy(part.context), torch.from_numpy(part.actions)).numpy()
        noise = np.random.default_rng(seed).normal(size=rollout.shape).astype(np.float32)
        return dataclasses.replace(part, future=rollout if exact else rollout + noise)

    cfg = dataclasses.replace(CFG, cv=CVConfig(seeds=[0], n_folds=3, n_bootstrap=100))
    learned = Splits(
        train=with_future(splits.train, True, 0),
        val=with_future(splits.val, False, 1),
        test=with_future(splits.test, False, 2),
    )
    res = evaluate_guard(wm, _probe(wm, learned), learned, cfg, variants=[])
    assert res.memorised == ["train"]
    by_split = res.guard_latent_by_split
    assert by_split["train"]["median_ratio"] < 1e-6 < by_split["test"]["median_ratio"]
    assert by_split["train"]["p_smaller_than_test"] < 1e-6 and by_split["val"]["p_smaller_than_test"] > 0.01
    assert by_split["test"]["attempts"] == 30 and "p_smaller_than_test" not in by_split["test"]
    report = render_markdown(res, {})
    cv_part = report.split("## Cross-validation")[1]
    assert "**Memorised:** the rollout/z_t ratios of the train attempts" in cv_part
    readout_part = report.split("## Where along the horizon the outcome becomes readable")[1]
    assert "**Memorised:** the rollout/z_t ratios of the train attempts" in readout_part  # the same pool

    alike = Splits(**{s: with_future(p, False, i) for i, (s, p) in enumerate(splits.present().items())})
    res = evaluate_guard(wm, _probe(wm, alike), alike, cfg, variants=[])
    assert res.memorised == [] and set(res.guard_latent_by_split) == {"train", "val", "test"}
    assert "**Memorised:**" not in render_markdown(res, {})


def test_the_outcome_direction_of_real_futures_is_read_off_the_rollout(world_model_factory, attempt_factory):
    """Real futures that differ from the rollout only by a failure shift separate the outcomes, yet the
    rollout does not carry it: the probe fit on real futures reads near chance on the rollout. When the
    outcome is a direction of the rollout itself, the same probe reads it there too."""
    import torch

    from lerobot_contactguard.evaluation.report import render_markdown

    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint(), sizes=(60, 30, 60))

    def rollout_of(part):
        with torch.no_grad():
            return wm.rollout(torch.from_numpy(part.context), torch.from_numpy(part.actions)).numpy()

    def hidden(part, seed):  # labels at random, shown only by the real future
        labels = (np.random.default_rng(seed).random(len(part)) < 0.5).astype(np.int64)
        future = rollout_of(part)
        future[:, -1, 0] += 4.0 * (2 * labels - 1) * future[:, -1].std()
        return dataclasses.replace(part, labels=labels, future=future)

    def carried(part, seed):  # labels = a direction of the rollout's own final latent
        future = rollout_of(part)
        labels = (future[:, -1, 0] > np.median(future[:, -1, 0])).astype(np.int64)
        return dataclasses.replace(part, labels=labels, future=future)

    for make, on_rollout in ((hidden, lambda auc: abs(auc - 0.5) < 0.2), (carried, lambda auc: auc > 0.9)):
        parts = Splits(**{s: make(p, i) for i, (s, p) in enumerate(splits.present().items())})
        res = evaluate_guard(wm, _probe(wm, parts), parts, CFG, variants=[])
        d = res.outcome_direction
        assert d["auc_on_real_future"] > 0.9 and on_rollout(d["auc_on_rollout"]), (make.__name__, d)
        assert f"**{d['auc_on_rollout']:.3f} on the rollout's z_hat_{{t+K}}**" in render_markdown(res, {})

    no_future = evaluate_guard(wm, _probe(wm, splits), splits, CFG, variants=[])
    assert no_future.outcome_direction is None and no_future.guard_latent_by_split == {}


def test_a_world_model_with_a_forecaster_is_scored_and_reported_on_its_forecast(
    world_model_factory, attempt_factory
):
    """The guard's feature is the forecaster's z_hat_{t+K}: the ContactGuard row scores the forecast (here a
    latent that moves with the chunk's step size, which z_t and the rollout do not show), and the report says
    the diagnostics at K are the forecaster's."""
    import torch

    from lerobot_contactguard.evaluation.report import render_markdown
    from lerobot_contactguard.train_predictor import with_forecaster

    wm = with_forecaster(world_model_factory(), horizon=5)
    dim, n_actions = wm.config.latent_dim, wm.action_dim
    weight = torch.zeros(dim, dim + 2 * n_actions)
    weight[:, :dim] = torch.eye(dim)
    weight[0, dim] = 10.0  # z_hat_0 = z_t0 + 10 * mean |step| of action 0
    wm.forecaster.weight.copy_(weight)
    wm.forecaster.summary_low.fill_(-1e3)  # a fitted range that clamps none of these chunks
    wm.forecaster.summary_high.fill_(1e3)
    wm.forecaster.fitted.fill_(True)
    splits = {}
    for seed, (name, n) in enumerate((("train", 60), ("val", 30), ("test", 60))):
        rng = np.random.default_rng(seed)
        shaky = np.arange(n) % 2  # failures: action 0 shakes
        actions = rng.normal(size=(n, 5, 4)) * 0.05
        actions[:, :, 0] += shaky[:, None] * rng.choice([-1.0, 1.0], size=(n, 5))
        part = attempt_factory(rng.normal(size=(n, 3, dim)), actions, shaky, np.arange(n), wm.fingerprint())
        forecast = part.predicted_latent(wm)  # (N, D): what the real z_{t+K} is, in this example
        future = np.repeat(forecast[:, None], 5, axis=1)
        splits[name] = dataclasses.replace(part, future=future)
    splits = Splits(**splits)
    assert np.allclose(
        splits.test.predicted_latent(wm)[:, 1:], splits.test.current_latent()[:, 1:], atol=1e-5
    )
    res = evaluate_guard(wm, _probe(wm, splits), splits, CFG, variants=[])
    auc = {r.name: r.metrics.auc for r in res.run()}
    assert res.guard_feature == "forecast" and auc["ContactGuard"] > 0.85 and auc["Current latent"] < 0.7
    assert (
        res.guard_latent_by_split["test"]["guard_latent_mse_at_k"] < 1e-8
    )  # the forecast is the real future here
    text = render_markdown(res, {})
    assert "The guard does not read this rollout" in text
    assert "on the forecaster's z_hat_{t+K}**" in text


def test_a_c_chosen_on_the_forecasts_is_chosen_again_in_each_cv_fold_while_the_baselines_choose_their_own(
    world_model_factory, attempt_factory
):
    """contactguard-fit chose the guard's C on out-of-fold forecasts of all its training and validation
    attempts, which are in the CV's pool: the guard's CV row repeats that choice inside each fold, on the fold's
    training attempts alone, with the fit's recorded folds, and says which C each fold chose. Current latent
    chooses its C from the grid in each fold, as under a guard whose grid was cross-validated on its training
    split."""
    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint(), sizes=(60, 30, 40))
    x, y = splits.train.predicted_latent(wm), splits.train.labels
    grid = [1e-4, 1.0]
    meta = {"C_chosen_by": "out-of-fold forecasts", "tau_folds": 3, "tau_fold_seeds": [7]}
    chosen = FailureProbe(ProbeConfig(C_grid=grid), metadata=meta)
    chosen.fit(x, y, chosen_C=(1e-4, {1e-4: 0.7, 1.0: 0.6}))
    fixed = FailureProbe(ProbeConfig(C=1e-4)).fit(x, y)
    by_cv = FailureProbe(ProbeConfig(C_grid=grid)).fit(x, y)
    cfg = dataclasses.replace(CFG, cv=CVConfig(seeds=[0, 1], n_folds=3, n_bootstrap=100))
    cv, notes = {}, {}
    for name, probe in (("chosen", chosen), ("fixed", fixed), ("by_cv", by_cv)):
        probe.choose_threshold(splits.val.predicted_latent(wm), splits.val.labels)
        res = evaluate_guard(wm, probe, splits, cfg, variants=[])
        cv[name] = {r.name: r.mean for r in res.cv}
        notes[name] = " ".join(res.notes)
    pooled = np.concatenate([f.predicted_latent(wm) for f in splits.present().values()])
    labels, picks = splits.pooled_labels(), []
    by_hand = out_of_fold_scores(
        lambda: ForecastChosenCProbe(ProbeConfig(C_grid=grid), CVConfig(seeds=[7], n_folds=3), picks),
        pooled,
        labels,
        splits.pooled_groups(),
        cfg.cv,
    )
    assert cv["chosen"]["ContactGuard"] == pytest.approx(per_seed_auc(labels, by_hand).mean())
    counts = ", ".join(f"C = {c:g} in {picks.count(c)}" for c in sorted(set(picks)))
    assert "chooses its C in each of its 6 folds" in notes["chosen"]
    assert f"(3 folds x 1 assignments) over [0.0001, 1.0]; chosen {counts}." in notes["chosen"]
    assert "chooses its C in each" not in notes["fixed"] + notes["by_cv"]
    assert cv["chosen"]["Current latent"] == cv["by_cv"]["Current latent"] != cv["fixed"]["Current latent"]


def test_baselines_c_grid_compares_every_baseline_at_its_own_c_and_leaves_the_guard_as_it_was_fit(
    world_model_factory, attempt_factory
):
    wm = world_model_factory()
    splits = _splits(attempt_factory, wm.fingerprint(), sizes=(60, 30, 40))
    probe = _probe(wm, splits)  # the paper's fixed C = 1
    grid = [1e-4, 1e-2]
    tuned = dataclasses.replace(CFG, baselines=dataclasses.replace(CFG.baselines, C_grid=grid))
    plain, own = (
        evaluate_guard(wm, probe, splits, CFG, variants=[]),
        evaluate_guard(wm, probe, splits, tuned, []),
    )
    by_hand = FailureProbe(ProbeConfig(C_grid=grid)).fit(splits.train.current_latent(), splits.train.labels)
    assert by_hand.C in grid and by_hand.cv_auc  # a C other than the guard's, chosen by CV on train
    expected = roc_auc_score(splits.test.labels, by_hand.predict_proba(splits.test.current_latent()))
    assert own.find("Current latent").metrics.auc == pytest.approx(expected)
    assert own.find("Current latent").metrics.auc != plain.find("Current latent").metrics.auc
    assert own.find("ContactGuard").metrics == plain.find("ContactGuard").metrics
    assert any(
        "Every fitted probe row but the guard's chooses its C" in n and "C = 1, fixed" in n for n in own.notes
    )
    assert not any("chooses its C" in n for n in plain.notes)
    with pytest.raises(ValueError, match=r"baselines.C_grid values must all be > 0, got \[0.1, 0.0\]"):
        BaselineConfig(C_grid=[0.1, 0.0])
