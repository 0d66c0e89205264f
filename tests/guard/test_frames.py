"""Camera frames -> the encoder's tensors: lerobot camera arrays and processed tensors, robot and dataset
keys, resizing of mixed sizes, and errors that name the camera."""

import numpy as np
import pytest
import torch

from lerobot_contactguard.guard.frames import camera_views, check_frame_shapes, frame_tensor

CPU = torch.device("cpu")
KEYS = ["observation.images.top", "observation.images.wrist"]


def test_a_camera_array_and_its_processed_tensor_give_the_same_frame():
    image = np.random.default_rng(0).integers(0, 256, size=(4, 6, 3), dtype=np.uint8)  # (H, W, 3)
    from_array = frame_tensor("top", image, CPU)
    from_tensor = frame_tensor("top", torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255, CPU)
    assert from_array.shape == (3, 4, 6) and from_array.dtype == torch.float32
    torch.testing.assert_close(from_array, from_tensor)
    assert float(from_array[0, 1, 2]) == pytest.approx(image[1, 2, 0] / 255)


def test_views_follow_the_camera_order_under_robot_or_dataset_keys():
    top, wrist = torch.zeros(3, 8, 8), torch.ones(3, 8, 8)
    views = camera_views({"wrist": wrist, "observation.images.top": top}, KEYS, {}, 16, CPU)
    assert views.shape == (1, 1, 2, 3, 8, 8)  # same sizes: not resized
    assert views[0, 0, 0].max() == 0 and views[0, 0, 1].min() == 1


def test_views_of_mixed_sizes_are_resized_to_the_image_size():
    observation = {"top": torch.rand(3, 8, 8), "wrist": torch.rand(3, 12, 20)}
    assert camera_views(observation, KEYS, {}, 16, CPU).shape == (1, 1, 2, 3, 16, 16)


@pytest.mark.parametrize(
    ("wrist", "shapes", "error", "message"),
    [
        (None, {}, KeyError, r"lacks camera 'observation.images.wrist' \(or 'wrist'\)"),
        (
            torch.rand(3, 8, 9),
            {"observation.images.wrist": [8, 8]},
            ValueError,
            "'observation.images.wrist': frame is 8x9",
        ),
        (
            torch.rand(3, 8, 8) * 2,
            {},
            ValueError,
            r"'observation.images.wrist': a float frame must be in \[0, 1\]",
        ),
        (torch.zeros(3, 8, 8, dtype=torch.int32), {}, TypeError, "must be uint8 or float"),
        ([[0.0]], {}, TypeError, "must be a torch.Tensor or a numpy array, got list"),
    ],
)
def test_a_bad_frame_is_named_by_its_camera(wrist, shapes, error, message):
    observation = {"top": torch.rand(3, 8, 8)} | ({} if wrist is None else {"wrist": wrist})
    with pytest.raises(error, match=message):
        camera_views(observation, KEYS, shapes, 16, CPU)


def test_frame_shapes_must_name_cameras_and_pixel_sizes():
    assert check_frame_shapes(None, KEYS) == {}
    assert check_frame_shapes({"observation.images.top": (32, 40)}, KEYS) == {
        "observation.images.top": [32, 40]
    }
    with pytest.raises(ValueError, match="not a camera"):
        check_frame_shapes({"observation.images.front": [32, 32]}, KEYS)
    with pytest.raises(ValueError, match=r"must be \[H, W\] in pixels"):
        check_frame_shapes({"observation.images.top": [32, 0]}, KEYS)
