"""AttemptFeatures: the world model's view of labelled grasp attempts, encoded once, rolled out on demand.

For attempt i with anchor t: ``context[i]`` (C, D) are the latents of frames t-C+1 .. t (all the world
model's camera views), ``actions[i]`` (K, A) the recorded actions t .. t+K-1 normalised by the world model.
``current_latent()`` is z_t, ``predicted_latent(wm)`` is z_hat_{t+K} (the guard's feature).
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from lerobot_contactguard.attempts.extract import GraspAttempt, episode_columns

FEATURES_TENSORS = "features.safetensors"
FEATURES_META = "features.json"
UNLABELLED = -1
_ARRAYS = (
    "context",
    "actions",
    "labels",
    "episode_index",
    "attempt_index",
    "closure_frame",
    "anchor_frame",
    "weak",
)


@dataclass
class AttemptFeatures:
    """Per-attempt arrays over N attempts (numpy, CPU).

    Attributes:
        context: (N, C, D) float32 latents of the C frames ending at the anchor.
        actions: (N, K, A) float32 recorded actions from the anchor, in the world model's normalised space.
        labels: (N,) int64, 1 = failure, 0 = success, -1 = unlabelled.
        episode_index, attempt_index, closure_frame, anchor_frame: (N,) int64 (frames episode-relative).
        weak: (N,) bool, True for weak (gripper-inferred) labels.
        failure_kind: (N,) object array of str, "" where none.
        state: (N, C, S) float32 normalised ``observation.state`` when the world model uses state, else None.
        metadata: JSON (world_model_fingerprint, camera_keys, n_context, horizon, dataset root, ...).
    """

    context: np.ndarray
    actions: np.ndarray
    labels: np.ndarray
    episode_index: np.ndarray
    attempt_index: np.ndarray
    closure_frame: np.ndarray
    anchor_frame: np.ndarray
    weak: np.ndarray
    failure_kind: np.ndarray
    state: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.context)
        for name in (*_ARRAYS, "failure_kind"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"AttemptFeatures.{name} has {len(getattr(self, name))} rows, context has {n}."
                )
        if self.state is not None and len(self.state) != n:
            raise ValueError(f"AttemptFeatures.state has {len(self.state)} rows, context has {n}.")

    def __len__(self) -> int:
        return len(self.context)

    # ----- construction ------------------------------------------------------------------------------
    @classmethod
    def from_dataset(
        cls,
        world_model,
        dataset: LeRobotDataset,
        attempts: list[GraspAttempt],
        batch_size: int = 16,
        device: str | torch.device | None = None,
        horizon: int = 30,
    ) -> "AttemptFeatures":
        """Encodes the C-frame histories of ``attempts`` once and gathers their K actions.

        Frames are read by ``dataset[row]`` (only the needed frames are decoded); each batch of
        ``batch_size`` attempts is encoded in one call on ``device`` (default: the world model's).
        """
        if not attempts:
            raise ValueError(f"No grasp attempts to encode in {dataset.root}: check the trigger and k_pre.")
        device = torch.device(device) if device is not None else next(world_model.parameters()).device
        n_context = int(world_model.config.n_context)
        use_state = bool(world_model.config.use_state)
        _check_cameras(world_model.camera_keys, dataset)
        keys = ["action"] + (["observation.state"] if use_state else [])
        columns = episode_columns(dataset, keys)
        for att in attempts:
            _check_window(att, columns, n_context, horizon)
        context = _encode_histories(world_model, dataset, attempts, columns, n_context, batch_size, device)
        raw_actions = np.stack(
            [columns[a.episode_index]["action"][a.anchor_frame : a.anchor_frame + horizon] for a in attempts]
        )  # (N, K, A)
        state = None
        if use_state:
            raw_state = np.stack([_history(columns, a, n_context, "observation.state") for a in attempts])
            state = _normalise(world_model.normalize_state, raw_state)  # (N, C, S)
        return cls(
            context=context,
            actions=_normalise(world_model.normalize_actions, raw_actions),
            labels=np.array([UNLABELLED if a.label is None else a.label for a in attempts], dtype=np.int64),
            episode_index=np.array([a.episode_index for a in attempts], dtype=np.int64),
            attempt_index=np.array([a.attempt_index for a in attempts], dtype=np.int64),
            closure_frame=np.array([a.closure_frame for a in attempts], dtype=np.int64),
            anchor_frame=np.array([a.anchor_frame for a in attempts], dtype=np.int64),
            weak=np.array([a.weak for a in attempts], dtype=bool),
            failure_kind=np.array([a.failure_kind or "" for a in attempts], dtype=object),
            state=state,
            metadata={
                "world_model_fingerprint": world_model.fingerprint(),
                "camera_keys": list(world_model.camera_keys),
                "n_context": n_context,
                "horizon": horizon,
                "dataset_root": str(dataset.root),
                "fps": int(dataset.fps),
            },
        )

    # ----- features ----------------------------------------------------------------------------------
    def current_latent(self) -> np.ndarray:
        """z_t (N, D): the latent of the anchor frame."""
        return self.context[:, -1]

    @torch.no_grad()
    def predicted_latent(
        self, world_model, actions: np.ndarray | None = None, batch_size: int = 256
    ) -> np.ndarray:
        """z_hat_{t+K} (N, D): rollout of the context under ``actions`` (N, K, A), default the recorded ones."""
        actions = self.actions if actions is None else np.asarray(actions, dtype=np.float32)
        if actions.shape[0] != len(self):
            raise ValueError(
                f"actions must have {len(self)} rows (one chunk per attempt), got {actions.shape}."
            )
        device = next(world_model.parameters()).device
        out = []
        for start in range(0, len(self), batch_size):
            part = slice(start, start + batch_size)
            ctx = torch.from_numpy(self.context[part]).to(device)  # (B, C, D)
            act = torch.from_numpy(np.ascontiguousarray(actions[part])).to(device)  # (B, K, A)
            state = None if self.state is None else torch.from_numpy(self.state[part]).to(device)
            z = world_model.rollout(ctx, act, state) if state is not None else world_model.rollout(ctx, act)
            out.append(z[:, -1].float().cpu().numpy())  # (B, D)
        return np.concatenate(out)

    def select(self, mask: np.ndarray) -> "AttemptFeatures":
        """The attempts where ``mask`` (N,) bool is True, or at integer positions ``mask``."""
        take = {name: getattr(self, name)[mask] for name in (*_ARRAYS, "failure_kind")}
        state = None if self.state is None else self.state[mask]
        return AttemptFeatures(**take, state=state, metadata=dict(self.metadata))

    def labelled(self) -> "AttemptFeatures":
        """Only the attempts with a label."""
        return self.select(self.labels != UNLABELLED)

    # ----- I/O ---------------------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        """Writes features.safetensors + features.json into ``directory``."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {name: torch.from_numpy(np.ascontiguousarray(getattr(self, name))) for name in _ARRAYS}
        if self.state is not None:
            tensors["state"] = torch.from_numpy(np.ascontiguousarray(self.state))
        save_file(tensors, str(directory / FEATURES_TENSORS))
        meta = {"metadata": self.metadata, "failure_kind": self.failure_kind.tolist()}
        (directory / FEATURES_META).write_text(json.dumps(meta, indent=2))
        return directory

    @classmethod
    def load(cls, directory: str | Path) -> "AttemptFeatures":
        """Inverse of :meth:`save`."""
        directory = Path(directory)
        for name in (FEATURES_TENSORS, FEATURES_META):
            if not (directory / name).is_file():
                raise FileNotFoundError(f"{directory} has no {name}: not an AttemptFeatures directory.")
        tensors = {k: v.numpy() for k, v in load_file(str(directory / FEATURES_TENSORS)).items()}
        meta = json.loads((directory / FEATURES_META).read_text())
        return cls(
            **{name: tensors[name] for name in _ARRAYS},
            failure_kind=np.array(meta["failure_kind"], dtype=object),
            state=tensors.get("state"),
            metadata=meta["metadata"],
        )


def _check_cameras(camera_keys: list[str], dataset: LeRobotDataset) -> None:
    missing = [k for k in camera_keys if k not in dataset.features]
    if missing:
        raise KeyError(
            f"The world model's camera keys {missing} are not in {dataset.root} (cameras: {dataset.meta.camera_keys})."
        )


def _check_window(att: GraspAttempt, columns: dict, n_context: int, horizon: int) -> None:
    if att.episode_index not in columns:
        raise ValueError(f"Attempt {att} names episode {att.episode_index}, which the dataset does not have.")
    n_frames = len(columns[att.episode_index]["row"])
    if att.anchor_frame - n_context + 1 < 0 or att.anchor_frame + horizon > n_frames:
        raise ValueError(
            f"Attempt (episode {att.episode_index}, closure {att.closure_frame}) with anchor {att.anchor_frame} "
            f"needs frames {att.anchor_frame - n_context + 1}..{att.anchor_frame + horizon - 1}; the episode has "
            f"{n_frames}. Extract attempts with the same n_context and horizon."
        )


def _history(columns: dict, att: GraspAttempt, n_context: int, key: str) -> np.ndarray:
    """The C values of ``key`` (or dataset rows for ``key="row"``) ending at the anchor frame."""
    return columns[att.episode_index][key][att.anchor_frame - n_context + 1 : att.anchor_frame + 1]


def _normalise(fn, raw: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return fn(torch.as_tensor(raw, dtype=torch.float32)).numpy().astype(np.float32)


@torch.no_grad()
def _encode_histories(
    world_model,
    dataset: LeRobotDataset,
    attempts: list[GraspAttempt],
    columns: dict,
    n_context: int,
    batch_size: int,
    device: torch.device,
) -> np.ndarray:
    """Latents (N, C, D) of every attempt's C-frame history, encoded in batches of attempts."""
    size = int(world_model.config.image_size)
    out = []
    for start in tqdm(range(0, len(attempts), batch_size), desc="encode attempts", unit="batch"):
        rows = [_history(columns, a, n_context, "row") for a in attempts[start : start + batch_size]]
        frames = {
            int(r): _load_views(dataset, int(r), world_model.camera_keys, size) for r in np.unique(rows)
        }
        images = torch.stack(
            [torch.stack([frames[int(r)] for r in hist]) for hist in rows]
        )  # (B, C, V, 3, S, S)
        out.append(world_model.encode(images.to(device)).float().cpu().numpy())  # (B, C, D)
    return np.concatenate(out).astype(np.float32)


def _load_views(dataset: LeRobotDataset, row: int, camera_keys: list[str], size: int) -> torch.Tensor:
    """One frame's views (V, 3, size, size) float in [0, 1], resized as the encoder would."""
    item = dataset[row]
    return torch.stack([_resize(item[k], size) for k in camera_keys])  # (V, 3, size, size)


def _resize(image: torch.Tensor, size: int) -> torch.Tensor:
    """(3, H, W) uint8 or float in [0, 1] -> (3, size, size) float, with the encoder's interpolation."""
    image = image.float() / 255.0 if image.dtype == torch.uint8 else image.float()
    if image.shape[-2:] == (size, size):
        return image
    return F.interpolate(
        image[None], size=(size, size), mode="bilinear", antialias=True, align_corners=False
    )[0]
