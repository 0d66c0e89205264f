"""Camera frames -> the tensors the world model encodes.

A frame comes as a lerobot camera returns it (numpy (H, W, 3) uint8 or float in [0, 1]) or as a processed
tensor ((3, H, W) or (1, 3, H, W), uint8 or float in [0, 1]), under the dataset key
(``observation.images.top``) or the lerobot Robot's key (``top``). Every error names the camera key.
"""

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

CAMERA_PREFIX = "observation.images."
"""Dataset camera keys are this prefix + the lerobot Robot's camera name."""


def camera_views(
    observation: Mapping[str, Any],
    camera_keys: Sequence[str],
    frame_shapes: Mapping[str, Sequence[int]],
    image_size: int,
    device: torch.device,
) -> Tensor:
    """The newest frame of each camera, in ``camera_keys`` order -> (1, 1, V, 3, H, W) float32 in [0, 1].

    ``frame_shapes``: camera key -> [H, W] a frame must have (keys left out: any size). Views of different
    sizes are resized to ``image_size`` x ``image_size`` (pixels) before stacking, as the encoder resizes
    them anyway.
    """
    views = []  # V x (3, H, W)
    for key in camera_keys:
        view = frame_tensor(key, _camera_frame(observation, key, camera_keys), device)
        views.append(_check_size(key, view, frame_shapes.get(key)))
    if len({tuple(view.shape) for view in views}) > 1:
        size = (image_size, image_size)
        views = [F.interpolate(v[None], size=size, mode="bilinear", antialias=True)[0] for v in views]
    return torch.stack(views)[None, None]  # (1, 1, V, 3, H, W)


def check_frame_shapes(
    shapes: Mapping[str, Sequence[int]] | None, camera_keys: Sequence[str]
) -> dict[str, list[int]]:
    """camera key -> [H, W] of the training frames (pixels), checked; {} for no check."""
    out = {}
    for key, shape in (shapes or {}).items():
        if key not in camera_keys:
            raise ValueError(f"`frame_shapes` names {key!r}, which is not a camera of {list(camera_keys)}.")
        if len(shape) != 2 or not all(isinstance(n, int) and n > 0 for n in shape):
            raise ValueError(f"`frame_shapes[{key!r}]` must be [H, W] in pixels, got {shape!r}.")
        out[key] = list(shape)
    return out


def frame_tensor(key: str, value: Any, device: torch.device) -> Tensor:
    """One camera frame -> (3, H, W) float32 in [0, 1] on ``device``; names the key of a bad frame."""
    if isinstance(value, np.ndarray):
        if value.ndim != 3 or value.shape[-1] != 3:
            raise ValueError(
                f"{key!r}: a numpy frame must be (H, W, 3) as lerobot cameras return it, got {value.shape}."
            )
        image = torch.from_numpy(np.ascontiguousarray(value)).permute(2, 0, 1)  # (3, H, W)
    elif isinstance(value, Tensor):
        image = value[0] if value.ndim == 4 and value.shape[0] == 1 else value
        if image.ndim != 3 or image.shape[0] != 3:
            raise ValueError(
                f"{key!r}: a tensor frame must be (3, H, W) or (1, 3, H, W), got {tuple(value.shape)}."
            )
    else:
        raise TypeError(
            f"{key!r}: a frame must be a torch.Tensor or a numpy array, got {type(value).__name__}."
        )
    if image.dtype == torch.uint8:
        return image.to(device, torch.float32) / 255.0
    if not image.is_floating_point():
        raise TypeError(f"{key!r}: a frame must be uint8 or float in [0, 1], got {image.dtype}.")
    image = image.to(device, torch.float32)
    if not torch.isfinite(image).all():
        raise ValueError(f"{key!r}: the frame has NaN or infinite values.")
    low, high = torch.aminmax(image)
    if low < 0 or high > 1:
        raise ValueError(f"{key!r}: a float frame must be in [0, 1], got values in [{low:.3g}, {high:.3g}].")
    return image


def _camera_frame(observation: Mapping[str, Any], key: str, camera_keys: Sequence[str]) -> Any:
    """Camera ``key``'s frame in ``observation``, under the dataset key or the robot's."""
    short = key.removeprefix(CAMERA_PREFIX)
    if key not in observation and short not in observation:
        raise KeyError(
            f"observation lacks camera {key!r} (or {short!r}); the guard needs {list(camera_keys)}, "
            f"the observation has {sorted(observation)}."
        )
    return observation[key] if key in observation else observation[short]


def _check_size(key: str, view: Tensor, expected: Sequence[int] | None) -> Tensor:
    """``view`` (3, H, W), after checking it is ``expected`` ([H, W]; None: any size)."""
    if expected is not None and list(view.shape[1:]) != list(expected):
        raise ValueError(
            f"{key!r}: frame is {view.shape[1]}x{view.shape[2]} (H x W), the world model was trained "
            f"on {expected[0]}x{expected[1]} frames: set the camera to that size."
        )
    return view
