"""Real guard directories for the closed-loop tests: a tiny contactguard_wm reading the sim's top camera and a
real FailureProbe fit on that world model's rollouts under two families of chunks (tests/helpers/tiny_guard.py's
``chunk``: arm joints ramp up = success, down = failure) from random one-view contexts, saved with
``ContactGuard.save_pretrained`` at a chosen tau: 0 (every scored chunk is vetoed) or 1 (every one passes)."""

from pathlib import Path

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from torch import nn

from helpers.tiny_guard import ACTION_MEAN, ACTION_NAMES, ACTION_STD, IMAGE, TINY_SIZES, aloha_trigger, chunk
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.sim.constants import SIM_FPS
from lerobot_contactguard.sim.scene import SceneConfig
from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy

CAMERA = "observation.images.top"
SCENE = SceneConfig(image_height=16, image_width=16, cameras=("top",))
"""One small camera keeps the per-tick rendering cheap."""


def top_camera_world_model(seed: int = 0) -> ContactGuardWMPolicy:
    """A real contactguard_wm (1-block ViT, D=16) over the sim's top camera and its 14 actions."""
    config = ContactGuardWMConfig(
        image_size=IMAGE,
        **TINY_SIZES,
        device="cpu",
        input_features={CAMERA: PolicyFeature(FeatureType.VISUAL, (3, IMAGE, IMAGE))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (len(ACTION_NAMES),))},
        action_feature_names=list(ACTION_NAMES),
    )
    torch.manual_seed(seed)
    stats = {"action": {"mean": ACTION_MEAN, "std": ACTION_STD}}
    world_model = ContactGuardWMPolicy(config, dataset_stats=stats)
    for block in world_model.predictor.blocks:  # AdaLN-zero starts as the identity: let actions matter
        nn.init.normal_(block.ada[1].weight, std=0.5)
    return world_model.eval()


@torch.inference_mode()
def _predicted_latents(
    world_model: ContactGuardWMPolicy, kinds: list[str], seed: int, horizon: int
) -> np.ndarray:
    """z_hat_{t+K} (N, D), K = ``horizon``, of one random C-frame context per chunk kind."""
    rng = np.random.default_rng(seed)
    c = world_model.config.n_context
    images = torch.from_numpy(rng.random((len(kinds), c, 1, 3, IMAGE, IMAGE), dtype=np.float32))
    context = world_model.encode(images)  # (N, C, D)
    actions = torch.stack([torch.from_numpy(chunk(k, seed=i)[:horizon]) for i, k in enumerate(kinds)])
    return world_model.rollout(context, world_model.normalize_actions(actions))[:, -1].double().numpy()


def fit_probe(world_model: ContactGuardWMPolicy, k_pre: int, horizon: int) -> FailureProbe:
    """A FailureProbe bound to ``world_model``, fit on 32 K-step rollouts, tau from 16 more."""
    kinds = ["success", "failure"] * 16
    labels = np.array([k == "failure" for k in kinds], dtype=int)
    metadata = {"world_model_fingerprint": world_model.fingerprint(), "k_pre": k_pre, "horizon": horizon}
    probe = FailureProbe(metadata=metadata).fit(_predicted_latents(world_model, kinds, 1, horizon), labels)
    probe.choose_threshold(_predicted_latents(world_model, kinds[:16], 2, horizon), labels[:16])
    return probe


def save_guard(root: Path, tau: float, k_pre: int = 15, horizon: int = 30) -> Path:
    """Writes a guard directory at ``root`` whose probe threshold is ``tau``; returns ``root``."""
    world_model = top_camera_world_model()
    probe = fit_probe(world_model, k_pre, horizon)
    probe.tau = tau
    guard = ContactGuard(world_model, probe, aloha_trigger(), k_pre=k_pre, horizon=horizon, fps=SIM_FPS // 2)
    return guard.save_pretrained(root)
