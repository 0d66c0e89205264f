import json
import re
import shutil
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
from attempts.grasp_data import PIPER_NAMES, make_grasp_dataset
from helpers.datasets import make_dataset
from helpers.tiny_guard import tiny_guard, tiny_world_model
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts.extract import extract_attempts
from lerobot_contactguard.attempts.labels import LabelConfig, label_attempts
from lerobot_contactguard.evaluation.closed_loop import (
    NO_CLOSURE,
    ClosedLoopReport,
    EpisodeResult,
    mode_metrics,
    write_report,
)
from lerobot_contactguard.evaluation.out_of_fold import C_ON_FORECASTS
from lerobot_contactguard.features import AttemptFeatures
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.robots.trigger import GripperTrigger
from lerobot_contactguard.scripts import contactguard_eval, contactguard_fit
from lerobot_contactguard.sim.constants import SPLITS

K_PRE, HORIZON, FPS = 15, 30, 15
LABELS = LabelConfig(source="episode_field")


def _episodes(n: int, seed: int) -> list[dict]:
    """n episodes, two closures each (frames 30 and 65), held or not at random, both outcomes present."""
    held = np.random.default_rng(seed).random((n, 2)) < 0.5
    held[0], held[1] = (True, False), (False, True)
    return [{"n_frames": 100, "closures": [(30, bool(a)), (65, bool(b))]} for a, b in held]


def _features(wm, dataset, trigger) -> AttemptFeatures:
    attempts, _ = extract_attempts(dataset, trigger, K_PRE, wm.config.n_context, HORIZON)
    return AttemptFeatures.from_dataset(
        wm, dataset, label_attempts(attempts, dataset, LABELS, trigger), horizon=HORIZON
    )


@pytest.fixture(scope="module")
def guard_and_data(tmp_path_factory):
    """Train / val / test grasp datasets and a guard directory fit on train + val, as contactguard-fit writes."""
    tmp = tmp_path_factory.mktemp("eval")
    roots = {}
    for i, (split, n) in enumerate((("train", 8), ("val", 5), ("test", 6))):
        make_grasp_dataset(tmp / split, _episodes(n, seed=i), fps=FPS, seed=i)
        roots[split] = tmp / split
    datasets = {s: LeRobotDataset(f"local/{s}", root=r) for s, r in roots.items()}
    wm = tiny_world_model(datasets["train"].meta, adaln_std=None)
    trigger = GripperTrigger.from_preset("piper", PIPER_NAMES)
    train, val = (_features(wm, datasets[s], trigger) for s in ("train", "val"))
    probe = FailureProbe(
        metadata={"world_model_fingerprint": wm.fingerprint(), "k_pre": K_PRE, "horizon": HORIZON}
    )
    probe.fit(train.predicted_latent(wm), train.labels)
    probe.choose_threshold(val.predicted_latent(wm), val.labels)
    tiny_guard(wm, probe, trigger, save_to=tmp / "guard", k_pre=K_PRE, horizon=HORIZON, fps=FPS)
    return tmp / "guard", roots, probe.tau


def _argv(guard, roots, out, *extra):
    return [
        f"--guard={guard}",
        f"--test=[{roots['test']}]",
        f"--train=[{roots['train']}]",
        f"--val=[{roots['val']}]",
        "--labels.source=episode_field",
        f"--output_dir={out}",
        "--baselines.mlp_cheap=true",
        "--baselines.rnd_config.epochs=20",
        "--cv.seeds=[0,1]",
        "--cv.n_folds=3",
        "--cv.n_bootstrap=100",
        *extra,
    ]


def test_eval_writes_every_table_of_the_report(guard_and_data, tmp_path, monkeypatch):
    guard, roots, tau = guard_and_data
    monkeypatch.setattr(sys, "argv", ["contactguard-eval", *_argv(guard, roots, tmp_path / "out")])
    contactguard_eval.main()
    out = tmp_path / "out"
    assert {p.name for p in out.iterdir()} == {
        "metrics.json",
        "report.md",
        "roc.png",
        "p_fail_hist.png",
        "ablations.png",
        "rollout_error.png",
        "readout.png",
    }
    metrics = json.loads((out / "metrics.json").read_text())
    rows = {r["name"]: r for r in metrics["held_out"]}
    ran = [n for n, r in rows.items() if r["status"] == "ok"]
    assert ran == [
        "ContactGuard",
        "Current latent",
        "Current latent + chunk step size",
        "Direct-linear",
        "Direct-MLP small",
        "Direct-MLP large",
        "RND (success-only)",
        "Future latent (oracle: reads z_{t+K})",
    ]
    assert rows["ContactGuard"]["tau"] == pytest.approx(tau)  # the guard is evaluated as saved, not refit
    assert "no checkpoint given" in rows["World model, single view"]["reason"]
    assert rows["World model + state"]["status"] == "not run"
    for name in ran:
        r = rows[name]
        assert 0.0 <= r["auc"] <= 1.0
        assert r["tp"] + r["fn"] == r["n_failures"] == metrics["counts"]["test"]["failures"]
        assert r["fp"] / (r["fp"] + r["tn"]) == pytest.approx(r["false_abort_rate"])
    assert set(metrics["ablations"]) == {"shuffled", "zero", "mean"}
    assert metrics["counterfactual_swap"]["Current latent"]["mean_delta"] == 0.0
    cv = {r["name"]: r for r in metrics["cross_validation"]}
    assert set(cv) == {
        "ContactGuard",
        "Current latent",
        "Current latent + chunk step size",
        "Direct-linear",
        "RND (success-only)",
        "Future latent (oracle: reads z_{t+K})",
    }
    err = metrics["rollout_error"]  # per rollout step, against the real future latents of the test attempts
    assert len(err["rollout"]) == len(err["persistence"]) == HORIZON
    n_test = metrics["counts"]["test"]["failures"] + metrics["counts"]["test"]["successes"]
    assert err["count"] == [n_test] * HORIZON and min(err["persistence"]) > 0.0
    assert "Future latent (oracle: reads z_{t+K})" not in metrics["counterfactual_swap"]
    readout = metrics["readout_along_horizon"]  # the CV protocol along the horizon; its ends are CV rows
    assert readout["steps"][0] == 1 and readout["steps"][-1] == HORIZON
    assert readout["current"] == pytest.approx(cv["Current latent"]["mean"])
    assert readout["rollout"][-1] == pytest.approx(cv["ContactGuard"]["mean"])
    assert readout["real"][-1] == pytest.approx(cv["Future latent (oracle: reads z_{t+K})"]["mean"])
    assert all(len(r["seed_aucs"]) == 2 for r in cv.values())
    ci = metrics["bootstrap_vs_reference"]["ContactGuard"]
    assert ci["low"] <= ci["difference"] <= ci["high"] and ci["reference"] == "Current latent"
    report = (out / "report.md").read_text()
    assert (
        "| Direct-linear |" in report
        and "not run: no checkpoint given" in report
        and "![roc](roc.png)" in report
        and "## How the rollout tracks the real future" in report
    )


def test_without_train_and_val_only_the_frozen_guard_runs(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    cfg = contactguard_eval.EvalConfig(
        guard=guard,
        test=[roots["test"]],
        labels=LABELS,
        output_dir=tmp_path,
        cv=contactguard_eval.CVConfig(enabled=False),
    )
    res = contactguard_eval.run(cfg)
    assert [r.name for r in res.run()] == ["ContactGuard"]
    assert "needs train and validation" in next(r.reason for r in res.held_out if r.name == "Current latent")
    assert set(res.ablations) == {"shuffled", "zero", "mean"}  # the frozen guard's ablations need only test


def test_a_dataset_without_closures_is_a_clear_error(guard_and_data, tmp_path, monkeypatch, capsys):
    guard, _, _ = guard_and_data
    empty = make_grasp_dataset(tmp_path / "empty", [{"n_frames": 40, "closures": []}], fps=FPS)
    argv = [
        "contactguard-eval",
        f"--guard={guard}",
        f"--test=[{Path(empty.root)}]",
        f"--output_dir={tmp_path / 'o'}",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as exit_info:
        contactguard_eval.main()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("contactguard-eval: error: No grasp attempts found")


def test_train_without_val_is_refused(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    with pytest.raises(ValueError, match="both --train and --val"):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"]], train=[roots["train"]])


def test_every_root_that_is_not_a_dataset_is_named_and_none_is_created(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    moved = [tmp_path / "moved_train", tmp_path / "moved_val"]
    with pytest.raises(
        FileNotFoundError,
        match=r"not a LeRobot dataset .*: --train \['.*moved_train'\]; --val \['.*moved_val'\]",
    ):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"]], train=[moved[0]], val=[moved[1]])
    assert not any(p.exists() for p in moved)


def test_a_cross_fit_folder_without_a_second_stage_is_refused_before_encoding(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    with pytest.raises(FileNotFoundError, match=r"--cross_fit: .*train has no train_predictor\.json"):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"]], cross_fit=roots["train"])


def test_a_dataset_with_other_actions_is_refused(guard_and_data, tmp_path):
    guard, _, _ = guard_and_data
    other = make_dataset(tmp_path / "other", action_dim=5)
    cfg = contactguard_eval.EvalConfig(
        guard=guard, test=[Path(other.root)], labels=LABELS, output_dir=tmp_path / "o"
    )
    with pytest.raises(ValueError, match=r"The dataset .*other has 5 action values .*, the world model 7"):
        contactguard_eval.run(cfg)


def test_the_guards_own_training_split_is_not_accepted_as_held_out(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    fitted = tmp_path / "fitted_guard"
    shutil.copytree(guard, fitted)
    info = json.loads((fitted / "guard.json").read_text())
    info["metadata"]["probe_training"] = {"train_root": str(roots["train"]), "val_root": str(roots["val"])}
    (fitted / "guard.json").write_text(json.dumps(info))
    for split in ("train", "val"):
        cfg = contactguard_eval.EvalConfig(
            guard=fitted, test=[roots[split]], labels=LABELS, output_dir=tmp_path / split
        )
        with pytest.raises(ValueError, match=rf"reads episodes \[0, 1, 2, .* of the guard's {split} split"):
            contactguard_eval.run(cfg)
        assert not (tmp_path / split).exists()


def test_a_guard_whose_c_was_chosen_on_its_forecasts_chooses_it_again_in_each_cv_fold(
    guard_and_data, tmp_path, monkeypatch
):
    """contactguard-fit --fit_on=future --probe.C_grid chooses C on the out-of-fold forecasts of train and val,
    which are in the CV's pool: contactguard-eval's guard row repeats the choice in each fold, with the folds
    the fit recorded, and the report says which C each fold chose."""
    guard, roots, _ = guard_and_data
    fitted = tmp_path / "guard_grid"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "contactguard-fit",
            f"--world_model={guard / 'world_model'}",
            f"--train.root={roots['train']}",
            f"--val.root={roots['val']}",
            "--trigger.preset=piper",
            "--labels.source=episode_field",
            f"--k_pre={K_PRE}",
            f"--horizon={HORIZON}",
            "--fit_on=future",
            "--tau_from=out_of_fold",
            "--tau_folds=2",
            "--tau_fold_seeds=[0,1]",
            "--probe.C_grid=[0.01,1.0]",
            f"--output_dir={fitted}",
        ],
    )
    contactguard_fit.main()
    meta = json.loads((fitted / "probe.json").read_text())
    assert (meta["tau_folds"], meta["tau_fold_seeds"], meta["C_chosen_by"]) == (2, [0, 1], C_ON_FORECASTS)
    out = tmp_path / "out"
    monkeypatch.setattr(
        sys, "argv", ["contactguard-eval", *_argv(fitted, roots, out, "--future_frames=true")]
    )
    contactguard_eval.main()
    report = (out / "report.md").read_text()
    note = next(line for line in report.splitlines() if "chooses its C in each of its" in line)
    assert "in each of its 6 folds" in note and "(2 folds x 2 assignments) over [0.01, 1.0]" in note
    picks = [int(n) for n in re.findall(r"C = [0-9.e-]+ in (\d+)", note)]
    assert sum(picks) == 6  # every fold chose one C of the grid


def _fit_on_episodes(guard, roots, tmp_path) -> Path:
    """A copy of the guard as contactguard-fit records one fit on episodes 0-3 (train) and 4-5 (val) of the
    one dataset ``roots["train"]`` (8 episodes)."""
    fitted = tmp_path / "one_dataset_guard"
    shutil.copytree(guard, fitted)
    info = json.loads((fitted / "guard.json").read_text())
    one = str(roots["train"])
    info["metadata"]["probe_training"] = {
        "train_root": one, "train_episodes": [0, 1, 2, 3], "val_root": one, "val_episodes": [4, 5]
    }  # fmt: skip
    (fitted / "guard.json").write_text(json.dumps(info))
    return fitted


def test_one_dataset_is_evaluated_on_the_episodes_the_guard_was_not_fit_on(
    guard_and_data, tmp_path, monkeypatch
):
    """--<split>_episodes: train, val and test are episodes of one dataset, as a user with one recording has
    them; each split reads its episodes' attempts only (two closures per episode)."""
    guard, roots, _ = guard_and_data
    fitted, one = _fit_on_episodes(guard, roots, tmp_path), roots["train"]
    out = tmp_path / "out"
    argv = [
        *_argv(fitted, {"test": one, "train": one, "val": one}, out),
        "--train_episodes=[0,1,2,3]",
        "--val_episodes=[4,5]",
        "--test_episodes=[6,7]",
    ]
    monkeypatch.setattr(sys, "argv", ["contactguard-eval", *argv])
    contactguard_eval.main()
    metrics = json.loads((out / "metrics.json").read_text())
    counts = {split: c["failures"] + c["successes"] for split, c in metrics["counts"].items()}
    assert counts == {"train": 8, "val": 4, "test": 4}
    assert metrics["provenance"]["episodes"] == {"train": [0, 1, 2, 3], "val": [4, 5], "test": [6, 7]}
    report = (out / "report.md").read_text()
    assert (
        f"Datasets (train: `{one}` (episodes [0, 1, 2, 3]); val: `{one}` (episodes [4, 5]); test: `{one}` (episodes [6, 7]))."
        in report
    )


def test_test_episodes_the_guard_was_fit_or_thresholded_on_are_refused(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    fitted = _fit_on_episodes(guard, roots, tmp_path)
    for episodes, split, shared in (([5, 6], "val", r"\[5\]"), (None, "train", r"\[0, 1, 2, 3\]")):
        cfg = contactguard_eval.EvalConfig(
            guard=fitted,
            test=[roots["train"]],
            test_episodes=episodes,
            labels=LABELS,
            output_dir=tmp_path / "o",
        )
        with pytest.raises(ValueError, match=rf"reads episodes {shared} of the guard's {split} split"):
            contactguard_eval.run(cfg)
        assert not (tmp_path / "o").exists()


def test_splits_that_share_episodes_or_select_episodes_of_several_roots_are_refused(guard_and_data):
    guard, roots, _ = guard_and_data
    one = roots["train"]
    with pytest.raises(ValueError, match=r"--train=.*train and --test=.*train both read episodes \[6\]"):
        contactguard_eval.EvalConfig(
            guard=guard,
            test=[one],
            test_episodes=[6, 7],
            train=[one],
            train_episodes=[0, 6],
            val=[roots["val"]],
        )
    with pytest.raises(
        ValueError, match=r"--test_episodes=\[0\] selects episodes of one dataset, but --test names 2"
    ):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"], one], test_episodes=[0])
    with pytest.raises(ValueError, match=r"--train=.*train and --test=.*train both read episodes \[6\]"):
        contactguard_eval.EvalConfig(
            guard=guard,
            test=[roots["test"], one],
            test_episodes=[None, [6, 7]],
            train=[one],
            train_episodes=[0, 6],
            val=[roots["val"]],
        )
    with pytest.raises(ValueError, match=r"--test_episodes\[1\]=\[9\]: the dataset at .*train has episodes"):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"], one], test_episodes=[None, [9]])
    two = contactguard_eval.EvalConfig(guard=guard, test=[roots["test"], one], test_episodes=[None, [6, 7]])
    assert [(s.root, s.episodes) for s in two.sources()["test"]] == [(roots["test"], None), (one, [6, 7])]
    with pytest.raises(
        ValueError, match=r"--test_episodes=\[5, 9\]: the dataset at .*test has episodes 0\.\.5, not \[9\]"
    ):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"]], test_episodes=[9, 5])


def test_a_used_output_dir_is_refused_before_anything_is_written(guard_and_data, tmp_path):
    guard, roots, _ = guard_and_data
    out = tmp_path / "used"
    out.mkdir()
    (out / "ablations.png").write_bytes(b"an earlier run's figure")
    with pytest.raises(FileExistsError, match="is not empty"):
        contactguard_eval.EvalConfig(guard=guard, test=[roots["test"]], labels=LABELS, output_dir=out)
    assert [p.name for p in out.iterdir()] == ["ablations.png"]


def _write_closed_loop(folder, first_p_fail, k_pre=15, first_seed=100):
    """A closed-loop report as contactguard-closed-loop writes it: the first two episodes (episode seeds
    ``first_seed`` on) fail unguarded, the guard (tau 0.5, ``k_pre`` frames before the closure, ``hold``) scores
    each grasp's first decision at ``first_p_fail``."""
    failed = [True, True, False, False]
    unguarded = [
        EpisodeResult(i, i, first_seed + i, "nominal", None, not f, "miss" if f else None, True, 80)
        for i, f in enumerate(failed)
    ]
    guarded = [
        EpisodeResult(i, i, first_seed + i, "nominal", "hold", False, NO_CLOSURE, False, 150, verdict="abort",
                      first_p_fail=p) if p > 0.5 else replace(unguarded[i], abort_mode="hold", verdict="pass",
                      first_p_fail=p)
        for i, p in enumerate(first_p_fail)
    ]  # fmt: skip
    report = ClosedLoopReport(
        config={"n_episodes": 4, "seed": 0},
        guard={"dir": "guard", "tau": 0.5, "k_pre": k_pre, "horizon": 30, "fps": 25},
        metrics={"hold": mode_metrics(unguarded, guarded, tau=0.5)},
        episodes=[asdict(r) for r in unguarded + guarded],
        runs={},
        seconds=1.0,
    )
    folder.mkdir()
    write_report(report, folder)


def test_compare_reads_each_benchmark_reports_signed_and_labelled_plan_auc(tmp_path):
    """A benchmark report with the signed and labelled plan AUCs, and an older one with neither, side by side."""
    from lerobot_contactguard.scripts import contactguard_compare
    from lerobot_contactguard.sim.report import labelled_predictability, plan_predictability

    rng = np.random.default_rng(0)

    def rows(n: int) -> list[dict]:  # a lateral miss to either side: the signed offset reads less of it
        offsets = rng.uniform(0.0, 0.06, n) * rng.choice([-1, 1], n)
        return [
            {
                "label": int(abs(x) > 0.03),
                "perturbation_mode": "lateral",
                "perturbation": {"lateral_offset": x},
            }
            for x in offsets
        ]

    rows_of = {"world_model": rows(60), "probe_train": rows(40), "probe_val": rows(20)}
    plan = plan_predictability([r for v in rows_of.values() for r in v])
    labelled = labelled_predictability(rows_of)
    splits = {name: {"attempts": len(v)} for name, v in rows_of.items()}
    reports = {
        "seed_a": {"splits": splits, "plan_predictability": plan, "plan_predictability_labelled": labelled},
        "seed_b": {"splits": splits, "plan_predictability": {"auc": 0.75}},  # written before either existed
    }
    runs = []
    for name, report in reports.items():
        (tmp_path / name).mkdir()
        _write_closed_loop(tmp_path / name / "closed_loop", [0.9, 0.7, 0.2, 0.1])
        (tmp_path / name / "simulate" / "report").mkdir(parents=True)
        (tmp_path / name / "simulate" / "report" / "report.json").write_text(json.dumps(report))
        runs.append(tmp_path / name)
    out = tmp_path / "compare"
    contactguard_compare.main([f"--runs=[{runs[0]},{runs[1]}]", f"--output_dir={out}"])
    comparison = json.loads((out / "compare.json").read_text())
    a, b = (r["plan"] for r in comparison["runs"])
    assert a["all"] == {"auc": plan["auc"], "auc_signed": plan["auc_signed"], "attempts": 120}
    assert a["labelled"]["attempts"] == 60 and a["labelled"]["auc_signed"] == labelled["auc_signed"]
    assert plan["auc_signed"] < plan["auc"] - 0.2
    assert b == {"all": {"auc": 0.75, "auc_signed": None, "attempts": 120}, "labelled": None}
    table = (out / "compare.md").read_text()
    assert f"| seed_a | {plan['auc']:.3f} / {plan['auc_signed']:.3f} (120) | " in table
    assert "| seed_b | 0.750 / n/a (120) | n/a |" in table


def test_compare_reads_two_anchors_of_the_same_episodes_as_one_guard_that_decides_twice(tmp_path):
    """Closed loops of the same episodes at k_pre 15 and 5: neither anchor alone prevents both failures without
    a false abort, vetoing when either exceeds its own tau does; runs of other episodes or of the same anchor
    are not paired."""
    from lerobot_contactguard.scripts import contactguard_compare

    _write_closed_loop(tmp_path / "at15", [0.9, 0.3, 0.6, 0.1], k_pre=15)  # reads failure 0, not failure 1
    _write_closed_loop(tmp_path / "at5", [0.2, 0.8, 0.1, 0.7], k_pre=5)  # reads failure 1, not failure 0
    _write_closed_loop(tmp_path / "other", [0.9, 0.8, 0.1, 0.1], k_pre=5, first_seed=200)  # other episodes
    _write_closed_loop(tmp_path / "again15", [0.9, 0.8, 0.1, 0.1], k_pre=15)  # the same anchor as at15
    runs = [tmp_path / n for n in ("at5", "at15", "other", "again15")]
    out = tmp_path / "compare"
    contactguard_compare.main([f"--runs=[{','.join(map(str, runs))}]", f"--output_dir={out}"])
    pairs = json.loads((out / "compare.json").read_text())["two_anchors"]
    assert [(p["runs"], p["k_pre"]) for p in pairs] == [([1, 0], [15, 5]), ([3, 0], [15, 5])]
    pair = pairs[0]
    assert (pair["episodes"], pair["failures"]) == (4, 2)
    # preventing both failures: one false abort for either anchor alone, none for both (tau 0.6 and 0.7)
    assert [pair[k]["fewest_false_aborts"]["false_aborts"] for k in ("early", "late", "both")] == [1, 1, 0]
    assert [pair[k]["best_within_false_aborts"]["prevented"] for k in ("early", "late", "both")] == [1, 1, 2]
    assert pair["both"]["meets_targets"] and not pair["early"]["meets_targets"]
    best = pair["both"]["best_within_false_aborts"]
    assert 0.6 <= best["tau_early"] < 0.9 and 0.7 <= best["tau_late"] < 0.8
    # both guards at their own tau 0.5: each vetoes one failure and one success
    assert (pair["both"]["at_taus"]["prevented"], pair["both"]["at_taus"]["false_aborts"]) == (2, 2)
    assert pairs[1]["early"]["meets_targets"]  # again15 alone separates the outcomes
    table = (out / "compare.md").read_text()
    assert "| at15 / at5 | 15 / 5 | 2 / 4 | 1 / 1 / 0 | 1 / 1 / 2 | 2 / 2 | yes |" in table


@pytest.mark.slow
def test_compare_tells_which_runs_hold_the_same_benchmark_and_first_stage(tmp_path):
    """Two contactguard-sim runs of one seed hold the same contents in every split, a third seed in none, even
    where one run's parquet files were written otherwise (another pyarrow, other row groups); the same first-stage
    weights read alike and retrained ones do not; a run without a part reads n/a there."""
    import pyarrow.parquet as pq
    import torch
    from helpers.sim import benchmark_flags

    from lerobot_contactguard.scripts import contactguard_compare
    from lerobot_contactguard.scripts.contactguard_sim import main as simulate
    from lerobot_contactguard.world_model import save_world_model

    world_model = tiny_world_model()
    runs = {name: tmp_path / name for name in ("seed0", "seed0_again", "seed1")}
    for name, run in runs.items():
        simulate(benchmark_flags(run / "simulate", seed=1 if name == "seed1" else 0))
        if name == "seed1":  # another first stage: one weight moved
            with torch.no_grad():
                next(world_model.parameters()).add_(1e-3)
        save_world_model(world_model, run / "train_world_model" / "checkpoints" / "last" / "pretrained_model")
        _write_closed_loop(run / "closed_loop", [0.9, 0.7, 0.2, 0.1])
    data = next((runs["seed0_again"] / "simulate" / "world_model" / "data").rglob("*.parquet"))
    before = data.read_bytes()
    pq.write_table(pq.read_table(data), data, row_group_size=7, compression="gzip")  # the same rows
    assert data.read_bytes() != before
    out = tmp_path / "compare"
    contactguard_compare.main([f"--runs=[{','.join(map(str, runs.values()))}]", f"--output_dir={out}"])
    a, again, other = (r["content"] for r in json.loads((out / "compare.json").read_text())["runs"])
    assert a == again and a["second stage"] is None
    assert all(a[split] != other[split] for split in SPLITS) and a["first stage"] != other["first stage"]
    parts = [a[part][:12] for part in (*SPLITS, "first stage")]
    assert f"| seed0 | {' | '.join(parts)} | n/a |\n" in (out / "compare.md").read_text()
    contactguard_compare.main(
        [f"--runs=[{runs['seed0']},{runs['seed0_again']}]", f"--output_dir={out / 'two'}"]
    )
    alike = " | ".join(f"{part} =" for part in parts)  # each part the same in every run compared
    assert f"| seed0_again | {alike} | n/a |\n" in (out / "two" / "compare.md").read_text()


def test_compare_labels_two_clones_demo_folders_apart(tmp_path):
    """Two clones' ``outputs/demo`` (the same folder name) get a column and a row each, labelled by the path parts
    that differ, not both ``demo``."""
    from lerobot_contactguard.evaluation.compare import run_labels
    from lerobot_contactguard.scripts import contactguard_compare

    runs = [tmp_path / clone / "outputs" / "demo" for clone in ("clone_a", "clone_b")]
    for run, scores in zip(runs, ([0.9, 0.7, 0.2, 0.1], [0.9, 0.2, 0.7, 0.1]), strict=True):
        run.mkdir(parents=True)
        _write_closed_loop(run / "closed_loop", scores)
    out = tmp_path / "compare"
    contactguard_compare.main([f"--runs=[{runs[0]},{runs[1]}]", f"--output_dir={out}"])
    table = (out / "compare.md").read_text()
    assert "| clone_a/outputs/demo | `hold` | 1.000 | 0.000 |" in table  # each row its own clone's numbers
    assert "| clone_b/outputs/demo | `hold` | 0.500 | 0.500 |" in table
    assert run_labels(["x/demo", "y/demo4242", "z/demo"]) == ["x/demo", "demo4242", "z/demo"]


def test_two_eval_runs_side_by_side_through_contactguard_compare(guard_and_data, tmp_path, capsys):
    """Two real contactguard-eval outputs (different CV seeds): compare's table holds each run's own numbers."""
    from lerobot_contactguard.scripts import contactguard_compare

    guard, roots, _ = guard_and_data
    runs = [tmp_path / "seed_a", tmp_path / "seed_b"]
    for run, seeds in zip(runs, ("[0,1]", "[2,3]"), strict=True):
        argv = [a for a in _argv(guard, roots, run) if not a.startswith("--cv.seeds")]
        contactguard_eval.main([*argv, f"--cv.seeds={seeds}"])
    for run, p_success in zip(
        runs, (0.2, 0.8), strict=True
    ):  # a closed loop beside each: 2 failures, 2 successes
        _write_closed_loop(run / "closed_loop", [0.9, 0.7, p_success, 0.1])
    out = tmp_path / "compare"
    contactguard_compare.main([f"--runs=[{runs[0]},{runs[1]}]", f"--output_dir={out}"])
    comparison = json.loads((out / "compare.json").read_text())
    assert comparison["reference"] == "Current latent"
    # read off each run's own episodes: seed_a separates them (tau 0.2 prevents both, no false abort), seed_b's
    # success at 0.8 costs one false abort of two to prevent both
    tradeoffs = [r["closed_loop"]["hold"]["tradeoff"] for r in comparison["runs"]]
    assert [t["meets_targets"] for t in tradeoffs] == [True, False]
    assert [t["fewest_false_aborts"]["false_abort_rate"] for t in tradeoffs] == [0.0, 0.5]
    assert "| seed_b | `hold` |" in (out / "compare.md").read_text()
    # every episode is `nominal` here: the one mode's AUC is the run's (seed_b: 3 of 4 pairs ordered)
    assert [
        r["closed_loop"]["hold"]["by_perturbation_mode"]["nominal"]["first_decision_auc"]
        for r in comparison["runs"]
    ] == [1.0, 0.75]
    for run, summary in zip(runs, comparison["runs"], strict=True):
        metrics = json.loads((run / "metrics.json").read_text())
        cv = {r["name"]: r["mean"] for r in metrics["cross_validation"]}
        assert {n: v["mean"] for n, v in summary["cv"].items()} == cv
        ci = metrics["bootstrap_vs_reference"]["ContactGuard"]
        assert summary["bootstrap"]["ContactGuard"]["difference"] == ci["difference"]
        # the guard's own test rows: its operating point, its chunk ablations and the swap, as eval wrote them
        guard_row = next(r for r in metrics["held_out"] if r["name"] == "ContactGuard")
        test = summary["guard_test"]
        assert (test["name"], test["tau"], test["recall"]) == (
            "ContactGuard",
            guard_row["tau"],
            guard_row["recall"],
        )
        assert test["ablations"] == {k: a["auc"] for k, a in metrics["ablations"].items()}
        assert set(test["ablations"]) >= {"shuffled", "zero"}
        assert test["swap_raised"] == metrics["counterfactual_swap"]["ContactGuard"]["fraction_raised"]
    both = [r["bootstrap"]["ContactGuard"] for r in comparison["runs"]]
    expected = all(b["excludes_zero"] for b in both) and len({b["difference"] > 0 for b in both}) == 1
    assert comparison["replicates"]["ContactGuard"] is expected
    table = (out / "compare.md").read_text()
    a = comparison["runs"][0]["guard_test"]
    auc = comparison["runs"][0]["test_auc"]["ContactGuard"]
    assert f"| seed_a | {auc:.3f} | {a['tau']:.3f} | {a['recall']:.3f} |" in table
    assert f"| {a['ablations']['shuffled']:.3f} |" in table and f"| {100 * a['swap_raised']:.0f} % |" in table
    assert (
        "| CV seed_a | CV seed_b |" in table
        and f"{comparison['runs'][1]['cv']['ContactGuard']['mean']:.3f}" in table
    )

    with pytest.raises(SystemExit) as exit_info:  # the same folder again: nothing is overwritten
        contactguard_compare.main([f"--runs=[{runs[0]},{runs[1]}]", f"--output_dir={out}"])
    assert exit_info.value.code == 2 and "exist already" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        contactguard_compare.main([f"--runs=[{runs[0]}]", f"--output_dir={tmp_path / 'one'}"])
    assert "at least two runs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        contactguard_compare.main([f"--runs=[{runs[0]},{tmp_path}]", f"--output_dir={tmp_path / 'no'}"])
    assert (
        f"run {tmp_path} has no evaluate/metrics.json or metrics.json or closed_loop"
        in capsys.readouterr().err
    )


def test_compare_reads_a_closed_loop_folder_beside_a_run_with_metrics(guard_and_data, tmp_path):
    """A contactguard-closed-loop output alone (no metrics) is a run: its closed loop and trade-off are read,
    the offline table holds only the run with metrics, and two closed loops alone compare without one."""
    from lerobot_contactguard.scripts import contactguard_compare

    guard, roots, _ = guard_and_data
    run = tmp_path / "demo"
    contactguard_eval.main(_argv(guard, roots, run))
    # cl_a separates its outcomes (a tau prevents both failures, no false abort); cl_b at tau 0.5 prevents one
    # failure and falsely aborts one success
    _write_closed_loop(tmp_path / "cl_a", [0.9, 0.7, 0.2, 0.1])
    _write_closed_loop(tmp_path / "cl_b", [0.9, 0.1, 0.8, 0.2])
    out = tmp_path / "compare"
    contactguard_compare.main([f"--runs=[{run},{tmp_path / 'cl_a'}]", f"--output_dir={out}"])
    comparison = json.loads((out / "compare.json").read_text())
    with_metrics, closed_only = comparison["runs"]
    assert "cv" in with_metrics and "closed_loop" not in with_metrics
    assert "cv" not in closed_only and closed_only["closed_loop"]["hold"]["tradeoff"]["meets_targets"] is True
    table = (out / "compare.md").read_text()
    assert "| CV demo | test demo |" in table and "CV cl_a" not in table and "| cl_a | `hold` |" in table
    contactguard_compare.main(
        [f"--runs=[{tmp_path / 'cl_a'},{tmp_path / 'cl_b'}]", f"--output_dir={tmp_path / 'cl'}"]
    )
    comparison = json.loads((tmp_path / "cl" / "compare.json").read_text())
    assert comparison["methods"] == [] and comparison["reference"] is None
    b = comparison["runs"][1]["closed_loop"]["hold"]
    assert (b["prevention_rate"], b["false_abort_rate"]) == (0.5, 0.5)
    assert b["first_decision_brier"] == pytest.approx((0.1**2 + 0.9**2 + 0.8**2 + 0.2**2) / 4)
    assert "| method |" not in (tmp_path / "cl" / "compare.md").read_text()
