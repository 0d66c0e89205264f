"""The guard's model card: what it says of the guard, its training and limits; the template ships in the wheel."""

import tomllib
from fnmatch import fnmatch
from pathlib import Path

import numpy as np
from helpers.paths import REPO_ROOT
from helpers.tiny_guard import predicted_latents, tiny_guard, tiny_probe, tiny_world_model
from huggingface_hub import ModelCard

from lerobot_contactguard.guard.model_card import template_text


def test_the_model_card_says_what_it_guards_how_it_was_trained_and_its_limits(guard, saved):
    card = ModelCard.load(saved / "README.md")
    text = card.text
    assert {"robotics", "lerobot", "contactguard"} <= set(card.data.tags)
    assert card.data.datasets == ["local/aloha_cube"] and card.data.license == "apache-2.0"
    for needle in (
        "# ContactGuard: transfer the cube",
        "| Robot | contactguard_aloha_sim |",
        "`observation.images.left_wrist`",
        "| Frame rate | 50 Hz |",
        "k_pre = 15 steps (0.30 s)",
        "steps = `200`",
        "| test_auc | 0.9731 |",
        "(16 attempts): ROC AUC 1.000, recall 1.000",
        "encoder `vit_tiny_patch16_224` (depth=1, patch_size=8, embed_dim=32, num_heads=2)",
        "| success_rate_guarded | 0.8 |",
        f"tau = {guard.tau:.4g}",
        "It abstains, it does not recover",
        "only as good as the probe's labelled attempts",
        'ContactGuard.from_pretrained("path/to/this/guard")',
    ):
        assert needle in text, needle


def test_a_card_without_results_says_so(tmp_path):
    world_model = tiny_world_model()
    bare = tiny_guard(world_model, tiny_probe(world_model))
    text = ModelCard.load(bare.save_pretrained(tmp_path / "g") / "README.md").text
    assert "No held-out metrics were recorded" in text and "No closed-loop runs were recorded" in text
    assert "| Task | not recorded |" in text
    assert "rolls the world model forward" in text and "forecast" not in text


def _card_of_fitted(world_model, folder: Path) -> str:
    """The card text of a tiny guard on ``world_model``, its forecaster marked fitted."""
    world_model.forecaster.fitted.fill_(True)
    guard = tiny_guard(world_model, tiny_probe(world_model))
    return ModelCard.load(guard.save_pretrained(folder) / "README.md").text


def test_a_guard_that_reads_a_forecaster_says_so(tmp_path):
    from lerobot_contactguard.train_predictor import with_forecaster

    world_model = with_forecaster(tiny_world_model(), horizon=30)
    world_model.forecaster.fitted.fill_(True)
    guard = tiny_guard(world_model, tiny_probe(world_model))
    text = ModelCard.load(guard.save_pretrained(tmp_path / "g") / "README.md").text
    assert "forecasts the latent\n30 steps ahead under that chunk" in text
    assert (
        "a linear forecaster of z_{t+30} fit by `contactguard-train-predictor --forecaster.fit=true`" in text
    )
    assert "rolls the world model forward" not in text
    text = _card_of_fitted(with_forecaster(tiny_world_model(), horizon=30, landmarks=64), tmp_path / "k")
    assert "the world model's kernel ridge forecaster: the current latent" in text
    assert "a kernel ridge (RBF, 64 landmark windows) forecaster of z_{t+30}" in text
    assert "plan residual" not in text
    text = _card_of_fitted(
        with_forecaster(tiny_world_model(), horizon=30, plan_residual=True), tmp_path / "r"
    )
    assert "mean action, and how far those lie from the plan the current latent predicts)" in text
    assert "linear (with the plan residual, `--forecaster.plan_residual=true`) forecaster of z_{t+30}" in text
    assert "over each of" not in text and "--forecaster.segments" not in text
    text = _card_of_fitted(with_forecaster(tiny_world_model(), horizon=30, segments=3), tmp_path / "s")
    assert "step sizes and mean action over each of 3 parts of it)" in text
    assert "linear (reading the chunk's mean action in 3 parts, `--forecaster.segments=3`) forecaster" in text


def test_a_probe_fit_on_the_real_futures_is_described_so(tmp_path):
    from lerobot_contactguard.guard import GuardMetadata

    world_model = tiny_world_model()
    cards = {}
    for fit_on in ("forecast", "future"):
        metadata = GuardMetadata(probe_training={"fit_on": fit_on})
        guard = tiny_guard(world_model, tiny_probe(world_model), metadata=metadata)
        cards[fit_on] = ModelCard.load(guard.save_pretrained(tmp_path / fit_on) / "README.md").text
    assert "fit on the real latent z(t+K) of\n  labelled grasp attempts" in cards["future"]
    assert "read at run time on the predicted z_hat(t+K)" in cards["future"]
    assert "on the predicted latent z_hat(t+K) of\n  labelled grasp attempts" in cards["forecast"]
    assert "real latent z(t+K)" not in cards["forecast"]


def test_the_repository_template_is_the_packaged_one():
    assert (REPO_ROOT / "model_cards" / "guard_card.md").read_text(encoding="utf-8") == template_text()


def test_the_template_is_package_data_so_a_wheel_ships_it():
    setuptools = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = setuptools.get("package-data", {}).get("lerobot_contactguard", [])
    assert any(fnmatch("templates/guard_card.md", p) for p in patterns), patterns


def test_the_card_says_how_tau_was_chosen_and_how_firmly_its_attempts_fix_it(tmp_path):
    """A bagged tau with its interval (as contactguard-fit records it) is described; a point-rule tau is not."""
    world_model = tiny_world_model()
    probe = tiny_probe(world_model)
    labels = np.array([0, 1] * 8)
    z_hat = predicted_latents(world_model, ["success", "failure"] * 8, 30, 2)  # (16, D)
    probe.choose_threshold(z_hat, labels, interval=True)
    low, high = probe.val_metrics["tau_low"], probe.val_metrics["tau_high"]
    text = ModelCard.load(tiny_guard(world_model, probe).save_pretrained(tmp_path / "g") / "README.md").text
    assert (
        f"on 300 class-stratified resamples of these attempts; 90 % of those taus lie in {low:.4g}-{high:.4g}"
        in text
    )
    probe.choose_threshold(z_hat, labels, resamples=0)
    text = ModelCard.load(tiny_guard(world_model, probe).save_pretrained(tmp_path / "p") / "README.md").text
    assert "resamples of these attempts" not in text
