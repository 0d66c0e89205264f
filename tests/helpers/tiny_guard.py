"""A tiny real ContactGuard for guard and Hub tests.

The world model is a real ``contactguard_wm`` (32-px images, a one-block ViT, D=16) with non-trivial action
statistics; the probe is a real FailureProbe fit on that world model's own K-step rollouts under two families
of chunks ("success": arm joints move up, "failure": they move down), so it tells the families apart.
"""

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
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


def tiny_world_model(seed: int = 0, n_context: int = 3, use_state: bool = False) -> ContactGuardWMPolicy:
    """A real contactguard_wm with a tiny encoder; its AdaLN modulation is given trained-like weights
    (AdaLN-zero starts every block as the identity, so a freshly built model ignores its actions).
    ``use_state`` adds a 14-d ``observation.state`` input with the same statistics as the actions."""
    inputs = {key: PolicyFeature(FeatureType.VISUAL, (3, IMAGE, IMAGE)) for key in CAMERAS}
    if use_state:
        inputs["observation.state"] = PolicyFeature(FeatureType.STATE, (len(ACTION_NAMES),))
    config = ContactGuardWMConfig(
        n_context=n_context,
        image_size=IMAGE,
        **TINY_SIZES,
        use_state=use_state,
        device="cpu",
        input_features=inputs,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (len(ACTION_NAMES),))},
        action_feature_names=list(ACTION_NAMES),
    )
    torch.manual_seed(seed)
    stats = {key: {"mean": ACTION_MEAN, "std": ACTION_STD} for key in ("action", "observation.state")}
    world_model = ContactGuardWMPolicy(config, dataset_stats=stats)
    for block in world_model.predictor.blocks:
        nn.init.normal_(block.ada[1].weight, std=0.5)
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
    """z_hat_{t+K} (N, D) of one random C-frame context per chunk kind, as contactguard-fit would build it."""
    rng = np.random.default_rng(seed)
    c = world_model.config.n_context
    contexts = []
    for _ in kinds:
        images = torch.stack(
            [torch.stack([f[key] for key in CAMERAS]) for f in frames(rng, c)]
        )  # (C, V, 3, H, W)
        contexts.append(world_model.encode(images[None])[0])  # (C, D)
    actions = torch.stack([torch.from_numpy(chunk(k, seed=i)[:horizon]) for i, k in enumerate(kinds)])
    z = world_model.rollout(torch.stack(contexts), world_model.normalize_actions(actions))  # (N, K, D)
    return z[:, -1].double().numpy()


def tiny_probe(world_model: ContactGuardWMPolicy, k_pre: int = 15, horizon: int = 30) -> FailureProbe:
    """A FailureProbe fit on 32 rollouts and thresholded on 16 more (label 1 = "failure" chunk)."""
    kinds = ["success", "failure"] * 16
    labels = np.array([k == "failure" for k in kinds], dtype=int)
    metadata = {"world_model_fingerprint": world_model.fingerprint(), "k_pre": k_pre, "horizon": horizon}
    probe = FailureProbe(metadata=metadata).fit(predicted_latents(world_model, kinds, horizon, 1), labels)
    probe.choose_threshold(predicted_latents(world_model, kinds[:16], horizon, 2), labels[:16])
    return probe


def aloha_trigger() -> GripperTrigger:
    return GripperTrigger.from_preset("aloha_sim", ACTION_NAMES)


def tiny_guard(world_model: ContactGuardWMPolicy, probe: FailureProbe, **kwargs) -> ContactGuard:
    """A ContactGuard at the paper's k_pre=15, K=30 (unless overridden) over the tiny parts."""
    kwargs.setdefault("fps", FPS)
    return ContactGuard(world_model, probe, aloha_trigger(), **kwargs)
