"""The processors are lerobot's standard steps, and normalise exactly as the policy's own buffers do."""

import torch
from helpers.world_model import TINY_POLICY, build_world_model


def test_standard_steps_and_normalisation_match_the_policy(tiny_dataset_root, tiny_dataset):
    policy, preprocessor, _ = build_world_model(tiny_dataset_root, **TINY_POLICY)
    names = [type(step).__name__ for step in preprocessor.steps]
    assert names == [
        "RenameObservationsProcessorStep",
        "AddBatchDimensionProcessorStep",
        "DeviceProcessorStep",
        "NormalizerProcessorStep",
    ]
    stats = tiny_dataset.meta.stats
    torch.testing.assert_close(
        policy.action_mean, torch.as_tensor(stats["action"]["mean"], dtype=torch.float32)
    )
    raw = torch.utils.data.default_collate([tiny_dataset[i] for i in (0, 30)])
    processed = preprocessor({k: v.clone() if torch.is_tensor(v) else v for k, v in raw.items()})
    torch.testing.assert_close(processed["action"], policy.normalize_actions(raw["action"]))
    assert not torch.allclose(processed["action"], raw["action"])
    # images pass through unchanged (float in [0, 1]); the encoder resizes them itself
    torch.testing.assert_close(processed["observation.images.top"], raw["observation.images.top"])
