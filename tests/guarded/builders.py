"""Tiny real parts for guarded-policy tests: a LeRobotDataset in tmp_path, ACT and Diffusion policies built
from it with lerobot's factory, and a real ContactGuard (tiny contactguard_wm + a FailureProbe).

The base policies are untrained; ACT's action head gets a wider random init so that its chunks swing the
gripper across the trigger threshold (closures to guard). The probe's weights are set, not fitted:
``p_fail="fail"`` gives P(fail) ~ 1 for every chunk, ``"pass"`` ~ 0, ``"mixed"`` depends on the latent.
"""

from pathlib import Path

import numpy as np
import torch
from helpers.tiny_guard import TINY_SIZES
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from torch import nn

from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.robots.piper import PIPER
from lerobot_contactguard.robots.trigger import GripperTrigger
from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy

PIPER_NAMES = list(PIPER.action_names)
TOP = "observation.images.top"
WM_IMAGE = 32
LATENT = TINY_SIZES["latent_dim"]


def make_robot_dataset(
    root: Path,
    action_names: list[str],
    cameras: dict[str, tuple[int, int]],
    n_episodes: int = 2,
    n_frames: int = 30,
    fps: int = 30,
    gripper_open: float = 100.0,
    joint_step: float = 2.0,
    seed: int = 0,
) -> LeRobotDataset:
    """Episodes whose gripper(s) (names containing 'gripper') close halfway; joints random-walk
    (``joint_step``: std of a step, robot units)."""
    rng = np.random.default_rng(seed)
    dim = len(action_names)
    features = {
        "action": {"dtype": "float32", "shape": (dim,), "names": list(action_names)},
        "observation.state": {"dtype": "float32", "shape": (dim,), "names": list(action_names)},
    }
    for name, (height, width) in cameras.items():
        features[f"observation.images.{name}"] = {
            "dtype": "image",
            "shape": (height, width, 3),
            "names": ["height", "width", "channels"],
        }
    grippers = [i for i, n in enumerate(action_names) if "gripper" in n]
    dataset = LeRobotDataset.create("local/guarded_test", fps, features=features, root=root, use_videos=False)
    for _ in range(n_episodes):
        joints = np.cumsum(rng.normal(0, joint_step, size=(n_frames, dim)), axis=0).astype(np.float32)
        joints[:, grippers] = gripper_open
        joints[n_frames // 2 :, grippers] = 0.0
        for f in range(n_frames):
            frame = {"action": joints[f], "observation.state": joints[max(f - 1, 0)], "task": "grasp"}
            for name, (height, width) in cameras.items():
                frame[f"observation.images.{name}"] = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return dataset


def tiny_act(dataset: LeRobotDataset, seed: int = 0, **overrides):
    """(policy, preprocessor, postprocessor): a small real ACT with lerobot's processors for ``dataset``."""
    torch.manual_seed(seed)
    kwargs = {
        "chunk_size": 20,
        "n_action_steps": 20,
        "dim_model": 32,
        "n_heads": 2,
        "dim_feedforward": 64,
        "n_encoder_layers": 1,
        "n_decoder_layers": 1,
        "use_vae": False,
        "pretrained_backbone_weights": None,
        "device": "cpu",
        "push_to_hub": False,
    } | overrides
    config = ACTConfig(**kwargs)
    policy = make_policy(config, ds_meta=dataset.meta).eval()
    preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    _shape_gripper_profile(policy, preprocessor, dataset)
    return policy, preprocessor, postprocessor


@torch.no_grad()
def _shape_gripper_profile(policy, preprocessor, dataset: LeRobotDataset) -> None:
    """Makes an untrained ACT's chunks look like grasps: the step-to-step profile comes from the decoder's
    position embeddings (observation-independent), each chunk starts with the gripper open (normalised +2)
    and swings across the closing threshold within the chunk."""
    policy.model.decoder_pos_embed.weight.mul_(10.0)
    head = policy.model.action_head
    nn.init.normal_(head.weight, std=0.4)
    first = preprocessor({k: v for k, v in dataset[0].items() if k.startswith("observation.")})
    chunk = policy.predict_action_chunk(first)[0]  # (T, A) normalised
    head.bias -= chunk.mean(dim=0)
    grippers = [i for i, n in enumerate(dataset.meta.features["action"]["names"]) if "gripper" in n]
    head.bias[grippers] += 2.0 - (chunk[0, grippers] - chunk.mean(dim=0)[grippers])


def tiny_diffusion(dataset: LeRobotDataset, seed: int = 0, **overrides):
    """(policy, preprocessor, postprocessor): a small real Diffusion policy (horizon 16, 8 action steps)."""
    torch.manual_seed(seed)
    kwargs = {
        "n_obs_steps": 2,
        "horizon": 16,
        "n_action_steps": 8,
        "drop_n_last_frames": 7,
        "down_dims": (16, 32),
        "kernel_size": 3,
        "n_groups": 4,
        "diffusion_step_embed_dim": 16,
        "spatial_softmax_num_keypoints": 4,
        "num_inference_steps": 2,
        "use_group_norm": True,
        "pretrained_backbone_weights": None,
        "device": "cpu",
        "push_to_hub": False,
    } | overrides
    config = DiffusionConfig(**kwargs)
    policy = make_policy(config, ds_meta=dataset.meta)
    preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    return policy.eval(), preprocessor, postprocessor


def tiny_world_model(
    action_names: list[str], camera_keys: list[str], stats: dict, seed: int = 0
) -> ContactGuardWMPolicy:
    """A real contactguard_wm (32-px views, one-block ViT, D=16) with the dataset's action stats."""
    config = ContactGuardWMConfig(
        n_context=3,
        image_size=WM_IMAGE,
        **TINY_SIZES,
        device="cpu",
        push_to_hub=False,
        input_features={
            key: PolicyFeature(FeatureType.VISUAL, (3, WM_IMAGE, WM_IMAGE)) for key in camera_keys
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (len(action_names),))},
        action_feature_names=list(action_names),
    )
    torch.manual_seed(seed)
    action_stats = {"action": {k: np.asarray(stats["action"][k]) for k in ("mean", "std")}}
    world_model = ContactGuardWMPolicy(config, dataset_stats=action_stats)
    for block in world_model.predictor.blocks:  # AdaLN-zero starts as the identity: make actions matter
        nn.init.normal_(block.ada[1].weight, std=0.5)
    return world_model.eval()


def tiny_guard(
    action_names: list[str],
    camera_keys: list[str],
    stats: dict,
    p_fail: str,
    trigger: GripperTrigger,
    k_pre: int = 5,
    horizon: int = 10,
    fps: float = 30,
    **kwargs,
) -> ContactGuard:
    """A real ContactGuard whose probe says fail (P~1), pass (P~0) or depends on the latent ("mixed")."""
    world_model = tiny_world_model(action_names, camera_keys, stats)
    coef = {"fail": np.zeros(LATENT), "pass": np.zeros(LATENT)}.get(p_fail)
    intercept = {"fail": 20.0, "pass": -20.0, "mixed": 0.0}[p_fail]
    if coef is None:
        coef = 4.0 * np.random.default_rng(1).normal(size=LATENT)
    probe = FailureProbe(
        tau=0.5,
        metadata={"world_model_fingerprint": world_model.fingerprint(), "k_pre": k_pre, "horizon": horizon},
        mean=np.zeros(LATENT),
        scale=np.full(LATENT, 0.05),
        coef=coef,
        intercept=intercept,
    )
    return ContactGuard(world_model, probe, trigger, k_pre=k_pre, horizon=horizon, fps=fps, **kwargs)


def piper_trigger() -> GripperTrigger:
    return GripperTrigger.from_preset("piper", PIPER_NAMES)


def save_base_policy(policy_and_processors, directory: Path) -> Path:
    """A base policy directory as lerobot-train writes its pretrained_model (config, weights, processors)."""
    policy, preprocessor, postprocessor = policy_and_processors
    policy.save_pretrained(directory)
    preprocessor.save_pretrained(directory)
    postprocessor.save_pretrained(directory)
    return directory


def frames_of(dataset: LeRobotDataset, keys: list[str]) -> list[dict[str, torch.Tensor]]:
    """Every dataset frame's observation (unbatched, as a robot gives it after lerobot's conversion)."""
    return [{key: dataset[i][key] for key in keys} for i in range(len(dataset))]
