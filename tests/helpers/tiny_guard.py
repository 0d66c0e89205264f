"""The one tiny world model and the one tiny guard of the test suite.

``tiny_world_model`` builds a real ``contactguard_wm`` (32-px images, a one-block ViT, D=16) either for a dataset
(``meta``: features, action names and stats from it, via lerobot's ``make_policy``) or from explicit cameras,
action names and statistics (default: the three ALOHA views and 14 ALOHA joints, with non-trivial action
statistics). AdaLN-zero starts every predictor block as the identity, so a freshly built model ignores its
actions: by default the modulation gets trained-like weights (``adaln_std``); ``perturb_std`` instead adds noise
to every parameter; set both to None for a model as built.

``tiny_guard`` puts a ContactGuard over such a world model with either a FailureProbe fit on the world model's
own K-step rollouts under two families of chunks ("success": arm joints move up, "failure": they move down), or
a probe with set weights ("fail": P(fail) ~ 1, "pass": ~ 0, "mixed": depends on the latent); optionally at a
given tau and saved.
"""

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy
from torch import nn

from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.robots.trigger import GripperTrigger
from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy

ACTION_NAMES = [
    f"{side}_{joint}.pos"
    for side in ("left", "right")
    for joint in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
]
CAMERAS = ["observation.images.top", "observation.images.left_wrist", "observation.images.right_wrist"]
GRIPPERS = (6, 13)
ACTION_MEAN = np.linspace(-0.5, 0.5, 14)
ACTION_STD = np.linspace(0.2, 1.0, 14)
ALOHA_STATS = {key: {"mean": ACTION_MEAN, "std": ACTION_STD} for key in ("action", "observation.state")}
"""Action (and state) statistics of the default tiny world model."""
IMAGE = 32
FPS = 50
TINY_SIZES = {
    "latent_dim": 16,
    "encoder_kwargs": {"depth": 1, "patch_size": 8, "embed_dim": 32, "num_heads": 2},
    "depth": 1,
    "heads": 2,
    "head_dim": 8,
    "ffn_dim": 32,
    "head_hidden_mult": 2,
    "sigreg_directions": 8,
}
"""A contactguard_wm small enough to build and run in milliseconds (1-block ViT, D=16)."""


def tiny_world_model(
    meta: LeRobotDatasetMetadata | None = None,
    *,
    cameras: Sequence[str] = CAMERAS,
    frame_shape: tuple[int, int] = (IMAGE, IMAGE),
    action_names: Sequence[str] | int = ACTION_NAMES,
    stats: dict[str, dict[str, Any]] | None = ALOHA_STATS,
    n_context: int = 3,
    use_state: bool = False,
    seed: int = 0,
    adaln_std: float | None = 0.5,
    perturb_std: float | None = None,
    **config: Any,
) -> ContactGuardWMPolicy:
    """A real, tiny contactguard_wm in eval mode.

    meta: build it for this dataset with lerobot's ``make_policy`` (features, action names and stats come from
        the dataset; ``cameras``, ``frame_shape``, ``action_names`` and ``stats`` are then ignored).
    cameras, frame_shape: the VISUAL inputs, each (3, *frame_shape).
    action_names: the action dimensions' names, or their number (unnamed).
    stats: ``dataset_stats`` (only "action" and "observation.state" are read); None: identity normalisation.
    use_state: adds a ``observation.state`` input as wide as the actions (without ``meta``).
    adaln_std: std of the predictor's AdaLN modulation weights (actions matter); None keeps AdaLN-zero.
    perturb_std: std of noise added to every parameter (another way to make actions matter); None: none.
    config: further ContactGuardWMConfig fields, overriding ``TINY_SIZES``.
    """
    sizes = {"image_size": IMAGE, **TINY_SIZES, "n_context": n_context, "use_state": use_state} | config
    torch.manual_seed(seed)
    if meta is not None:
        cfg = ContactGuardWMConfig(device="cpu", push_to_hub=False, **sizes)
        world_model = make_policy(cfg, ds_meta=meta)
    else:
        dim = action_names if isinstance(action_names, int) else len(action_names)
        inputs = {key: PolicyFeature(FeatureType.VISUAL, (3, *frame_shape)) for key in cameras}
        if use_state:
            inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (dim,))
        cfg = ContactGuardWMConfig(
            device="cpu",
            push_to_hub=False,
            input_features=inputs,
            output_features={"action": PolicyFeature(FeatureType.ACTION, (dim,))},
            action_feature_names=None if isinstance(action_names, int) else list(action_names),
            **sizes,
        )
        world_model = ContactGuardWMPolicy(cfg, dataset_stats=stats)
    with torch.no_grad():
        if adaln_std is not None:
            for block in world_model.predictor.blocks:
                nn.init.normal_(block.ada[1].weight, std=adaln_std)
        if perturb_std is not None:
            for param in world_model.parameters():
                param.add_(perturb_std * torch.randn_like(param))
    return world_model.eval()


def frames(rng: np.random.Generator, n: int = 1) -> list[dict[str, torch.Tensor]]:
    """n observations: each camera key -> a (3, 32, 32) float frame in [0, 1]."""
    return [
        {key: torch.from_numpy(rng.random((3, IMAGE, IMAGE), dtype=np.float32)) for key in CAMERAS}
        for _ in range(n)
    ]


def chunk(kind: str, closure: int | None = 10, length: int = 40, seed: int = 0) -> np.ndarray:
    """(length, 14) robot-unit chunk: grippers open (1.0) until ``closure``, then closed (0.0); the arm
    joints ramp up ("success") or down ("failure"), with a little noise."""
    rng = np.random.default_rng(seed)
    direction = {"success": 1.0, "failure": -1.0}[kind]
    ramp = direction * np.linspace(0.0, 1.0, length)[:, None]  # (T, 1)
    actions = ACTION_MEAN + ramp + 0.05 * rng.normal(size=(length, 14))
    actions[:, GRIPPERS] = 1.0
    if closure is not None:
        actions[closure:, GRIPPERS] = 0.0
    return actions.astype(np.float32)


@torch.inference_mode()
def predicted_latents(
    world_model: ContactGuardWMPolicy, kinds: list[str], horizon: int, seed: int
) -> np.ndarray:
    """z_hat_{t+K} (N, D) of one random C-frame context (every view of the world model) per chunk kind, as
    contactguard-fit would build it; the chunks are ``chunk(kind)`` (14 ALOHA joints)."""
    rng = np.random.default_rng(seed)
    config = world_model.config
    views = len(config.resolved_camera_keys())
    size = config.image_size
    images = rng.random((len(kinds), config.n_context, views, 3, size, size), dtype=np.float32)
    context = world_model.encode(torch.from_numpy(images))  # (N, C, D)
    actions = torch.stack([torch.from_numpy(chunk(k, seed=i)[:horizon]) for i, k in enumerate(kinds)])
    z = world_model.rollout(context, world_model.normalize_actions(actions))  # (N, K, D)
    return z[:, -1].double().numpy()


def _metadata(world_model: ContactGuardWMPolicy, k_pre: int, horizon: int) -> dict[str, Any]:
    return {"world_model_fingerprint": world_model.fingerprint(), "k_pre": k_pre, "horizon": horizon}


def tiny_probe(world_model: ContactGuardWMPolicy, k_pre: int = 15, horizon: int = 30) -> FailureProbe:
    """A FailureProbe fit on 32 rollouts and thresholded on 16 more (label 1 = "failure" chunk)."""
    kinds = ["success", "failure"] * 16
    labels = np.array([k == "failure" for k in kinds], dtype=int)
    probe = FailureProbe(metadata=_metadata(world_model, k_pre, horizon))
    probe.fit(predicted_latents(world_model, kinds, horizon, 1), labels)
    probe.choose_threshold(predicted_latents(world_model, kinds[:16], horizon, 2), labels[:16])
    return probe


def set_probe(
    world_model: ContactGuardWMPolicy, p_fail: str, k_pre: int = 15, horizon: int = 30
) -> FailureProbe:
    """A FailureProbe (tau 0.5) whose weights are set, not fit: ``p_fail="fail"`` gives P(fail) ~ 1 for every
    chunk, ``"pass"`` ~ 0, ``"mixed"`` depends on the latent."""
    latent = world_model.config.latent_dim
    intercept = {"fail": 20.0, "pass": -20.0, "mixed": 0.0}[p_fail]
    coef = 4.0 * np.random.default_rng(1).normal(size=latent) if p_fail == "mixed" else np.zeros(latent)
    return FailureProbe(
        tau=0.5,
        metadata=_metadata(world_model, k_pre, horizon),
        mean=np.zeros(latent),
        scale=np.full(latent, 0.05),
        coef=coef,
        intercept=intercept,
    )


def aloha_trigger(action_names: Sequence[str] = ACTION_NAMES) -> GripperTrigger:
    return GripperTrigger.from_preset("aloha_sim", list(action_names))


def tiny_guard(
    world_model: ContactGuardWMPolicy | None = None,
    probe: FailureProbe | str = "fit",
    trigger: GripperTrigger | None = None,
    *,
    tau: float | None = None,
    save_to: str | Path | None = None,
    k_pre: int = 15,
    horizon: int = 30,
    fps: float = FPS,
    **kwargs: Any,
) -> ContactGuard:
    """A real ContactGuard at k_pre=15, K=30 (the paper's; unless overridden) over tiny parts.

    world_model: default ``tiny_world_model()``.
    probe: a FailureProbe, or "fit" (``tiny_probe``: fit on the world model's rollouts), or "fail" / "pass" /
        "mixed" (``set_probe``).
    trigger: default the ALOHA gripper trigger over the world model's action names.
    tau: sets the probe's threshold (0: every scored chunk is vetoed, 1: every one passes).
    save_to: also writes the guard directory there (``ContactGuard.save_pretrained``).
    kwargs: further ContactGuard arguments.
    """
    world_model = tiny_world_model() if world_model is None else world_model
    if probe == "fit":
        probe = tiny_probe(world_model, k_pre, horizon)
    elif isinstance(probe, str):
        probe = set_probe(world_model, probe, k_pre, horizon)
    if tau is not None:
        probe.tau = tau
    if trigger is None:
        trigger = aloha_trigger(world_model.config.action_feature_names)
    guard = ContactGuard(world_model, probe, trigger, k_pre=k_pre, horizon=horizon, fps=fps, **kwargs)
    if save_to is not None:
        guard.save_pretrained(save_to)
    return guard
