import dataclasses
import json

import numpy as np
import pytest

from lerobot_contactguard.evaluation.ablations import AblationConfig
from lerobot_contactguard.evaluation.baselines import CURRENT, GUARD, BaselineConfig
from lerobot_contactguard.evaluation.cross_validation import CVConfig
from lerobot_contactguard.evaluation.evaluate import EvaluationConfig, evaluate_guard
from lerobot_contactguard.evaluation.held_out import Splits
from lerobot_contactguard.evaluation.readout import readout_along_horizon, readout_steps
from lerobot_contactguard.evaluation.report import write_outputs
from lerobot_contactguard.probe import FailureProbe

K, SHOWN_FROM = 8, 5  # the real future shows the outcome from step 5 on
CV = CVConfig(seeds=[0, 1], n_folds=3, n_bootstrap=100, readout_every=2)


def _splits(world_model, attempt_factory, sizes=(60, 30, 60)) -> Splits:
    """Attempts with random outcomes that neither the anchor nor the chunk shows; their recorded futures are
    the rollout with a failure shift added from step ``SHOWN_FROM`` on (the "cube falls" frames)."""
    import torch

    out = {}
    for seed, (name, n) in enumerate(zip(("train", "val", "test"), sizes, strict=True)):
        rng = np.random.default_rng(seed)
        labels = (rng.random(n) < 0.5).astype(np.int64)
        part = attempt_factory(
            rng.normal(size=(n, 3, 16)),
            rng.normal(size=(n, K, 4)),
            labels,
            np.arange(n),
            world_model.fingerprint(),
        )
        with torch.no_grad():
            future = world_model.rollout(
                torch.from_numpy(part.context), torch.from_numpy(part.actions)
            ).numpy()
        future[:, SHOWN_FROM - 1 :, 0] += 4.0 * (2 * labels[:, None] - 1) * future[:, -1:, 0].std()
        out[name] = dataclasses.replace(part, future=future)
    return Splits(**out)


def test_readout_steps_are_one_every_nth_and_the_horizon():
    assert readout_steps(30, 5) == [1, 5, 10, 15, 20, 25, 30]
    assert readout_steps(7, 5) == [1, 5, 7]
    assert readout_steps(1, 5) == [1]
    with pytest.raises(ValueError, match="every >= 1"):
        readout_steps(30, 0)
    with pytest.raises(ValueError, match="readout_every must be >= 0"):
        CVConfig(readout_every=-1)


def test_the_real_curve_rises_where_the_future_shows_the_outcome_and_the_rollout_stays_at_chance(
    world_model_factory, attempt_factory
):
    wm = world_model_factory()
    splits = _splits(wm, attempt_factory)
    curve = readout_along_horizon(wm, FailureProbe, splits, CV, every=2)
    assert curve.steps == [1, 2, 4, 6, 8] and curve.attempts == [150] * 5 and curve.pool == 150
    real = dict(zip(curve.steps, curve.real, strict=True))
    assert all(abs(real[k] - 0.5) < 0.2 for k in (1, 2, 4)), real
    assert all(real[k] > 0.95 for k in (6, 8)), real
    assert all(abs(a - 0.5) < 0.2 for a in curve.rollout), curve.rollout  # the rollout never saw the shift
    assert abs(curve.current - 0.5) < 0.2


def test_attempts_without_a_frame_k_steps_ahead_are_left_out_of_that_step(
    world_model_factory, attempt_factory
):
    wm = world_model_factory()
    splits = _splits(wm, attempt_factory)
    test = splits.test
    future = test.future.copy()
    future[:20, -3:] = np.nan  # 20 test attempts end 3 frames before K
    short = Splits(train=splits.train, val=splits.val, test=dataclasses.replace(test, future=future))
    curve = readout_along_horizon(wm, FailureProbe, short, CV, every=2)
    assert curve.attempts == [150, 150, 150, 130, 130]
    assert curve.real[-1] > 0.95  # the step is scored on the attempts that reach it
    no_future = Splits(train=splits.train, val=splits.val, test=dataclasses.replace(test, future=None))
    assert readout_along_horizon(wm, FailureProbe, no_future, CV, every=2) is None


def test_contactguard_eval_reports_the_curve_and_its_ends_match_the_cv_rows(
    world_model_factory, attempt_factory, tmp_path
):
    """Through evaluate_guard and write_outputs: the curve's z_t and k = K values are the Current latent and
    guard rows of the cross-validation table (same probe, pool and folds); report, JSON and plot are written."""
    wm = world_model_factory()
    splits = _splits(wm, attempt_factory)
    probe = FailureProbe().fit(splits.train.predicted_latent(wm), splits.train.labels)
    probe.choose_threshold(splits.val.predicted_latent(wm), splits.val.labels)
    cfg = EvaluationConfig(
        baselines=BaselineConfig(chunk_step_size=False, direct_linear=False, direct_mlp=False, rnd=False),
        ablations=AblationConfig(enabled=False, counterfactual=False),
        cv=dataclasses.replace(CV, methods=[GUARD, CURRENT]),
    )
    res = evaluate_guard(wm, probe, splits, cfg, variants=[], provenance={"k_pre": 4})
    rows = {r.name: r.mean for r in res.cv}
    assert res.readout.current == pytest.approx(rows[CURRENT])
    assert res.readout.rollout[-1] == pytest.approx(rows[GUARD])
    paths = write_outputs(res, tmp_path)
    report = paths["report"].read_text()
    section = report.split("## Where along the horizon the outcome becomes readable")[1]
    assert "(the gripper closes at k = 4)" in section and "| 4 (closure) | 150 |" in section
    assert f"| 8 | 150 | {res.readout.real[-1]:.3f} | {res.readout.rollout[-1]:.3f} |" in section
    saved = json.loads(paths["metrics"].read_text())["readout_along_horizon"]
    assert saved["steps"] == [1, 2, 4, 6, 8] and saved["real"] == pytest.approx(res.readout.real)
    assert paths["readout"].stat().st_size > 0 and "![readout](readout.png)" in report

    off_cfg = dataclasses.replace(
        cfg, cv=dataclasses.replace(cfg.cv, readout_every=0)
    )  # --cv.readout_every=0
    off = evaluate_guard(wm, probe, splits, off_cfg, variants=[])
    assert off.readout is None and off.cv  # the CV table still runs
    assert "outcome becomes readable" not in write_outputs(off, tmp_path / "off")["report"].read_text()
