"""Tiny real parts for guarded-policy tests: a LeRobotDataset in tmp_path, ACT and Diffusion policies built
from it with lerobot's factory, and a real ContactGuard (tiny contactguard_wm + a FailureProbe).

The base policies are untrained; ACT's action head gets a wider random init so that its chunks swing the
gripper across the trigger threshold (closures to guard). The guards are ``helpers.tiny_guard``'s, with a
probe whose weights are set, not fitted (``tiny_guard(world_model, "fail" | "pass" | "mixed")``).
"""

from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from torch import nn

from lerobot_contactguard.robots.piper import PIPER
from lerobot_contactguard.robots.trigger import GripperTrigger

PIPER_NAMES = list(PIPER.action_names)
TOP = "observation.images.top"
GUARD_TIMING = {"k_pre": 5, "horizon": 10, "fps": 30}
"""k_pre, K and fps of the guards over these short episodes (``helpers.tiny_guard.tiny_guard``)."""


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
