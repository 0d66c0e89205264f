"""AttemptFeatures: the world model's view of labelled grasp attempts, encoded once, rolled out on demand.

For attempt i with anchor t: ``context[i]`` (C, D) are the latents of frames t-C+1 .. t (all the world
model's camera views), ``actions[i]`` (K, A) the recorded actions t .. t+K-1 normalised by the world model.
``current_latent()`` is z_t, ``predicted_latent(wm)`` is z_hat_{t+K} (the guard's feature). With
``future=True`` the real latents of frames t+1 .. t+K are encoded too (``future[i]`` (K, D)): what the rollout
is meant to predict, for diagnostics and the oracle upper bound (``future_latent()`` is z_{t+K}). With
``future="last"`` only frame t+K is (``future[i]`` (1, D)): all that a probe fit on z_{t+K} reads, for a K-th of
the encoding.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from lerobot_contactguard.attempts.extract import DatasetSource, GraspAttempt, episode_columns
from lerobot_contactguard.attempts.find import find_attempts
from lerobot_contactguard.attempts.labels import LabelConfig
from lerobot_contactguard.robots.trigger import GripperTrigger
from lerobot_contactguard.world_model.latent_training import EpisodeLatents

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
_OPTIONAL = ("state", "future")  # saved as tensors when present
OPTIONAL_FIELDS = (*_OPTIONAL, "cause")
"""Per-attempt fields that may be None (``cause`` is text, saved in features.json)."""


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
        future: (N, K, D) float32 real latents of frames t+1 .. t+K (NaN past the episode end); (N, 1, D), frame
            t+K alone, when encoded with ``future="last"``; or None.
        cause: (N,) object array of str ("" where none), what each attempt was set up to test (its
            ``GraspAttempt.cause``), or None when no attempt has one.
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
    future: np.ndarray | None = None
    cause: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.context)
        for name in (*_ARRAYS, "failure_kind"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"AttemptFeatures.{name} has {len(getattr(self, name))} rows, context has {n}."
                )
        for name in OPTIONAL_FIELDS:
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ValueError(f"AttemptFeatures.{name} has {len(value)} rows, context has {n}.")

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
        future: bool | Literal["last"] = False,
    ) -> "AttemptFeatures":
        """Encodes the C-frame histories of ``attempts`` once and gathers their K actions.

        Frames are read by ``dataset[row]`` (only the needed frames are decoded); each batch of
        ``batch_size`` attempts is encoded in one call on ``device`` (default: the world model's).
        ``future`` also encodes the K frames after each anchor (``future``, for diagnostics); ``"last"`` only
        the K-th (z_{t+K}, for a probe fit on it).
        """
        if future not in (False, True, "last"):
            raise ValueError(f"future must be False, True or 'last', got {future!r}.")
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
        histories = [_history(columns, a, n_context, "row") for a in attempts]
        context = _encode_rows(world_model, dataset, histories, batch_size, device, "encode attempts")
        future_latents = None
        if future:
            future_latents = _encode_future(
                world_model, dataset, attempts, columns, horizon, batch_size, device, last=future == "last"
            )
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
            future=future_latents,
            cause=_causes(attempts),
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

    def future_latent(self) -> np.ndarray:
        """z_{t+K} (N, D): the real latent the rollout predicts (needs ``future``; NaN past an episode end)."""
        if self.future is None:
            raise ValueError(
                "these attempts were encoded without future latents (from_dataset(future=True))."
            )
        return self.future[:, -1]

    def predicted_latent(
        self, world_model, actions: np.ndarray | None = None, batch_size: int = 256
    ) -> np.ndarray:
        """z_hat_{t+K} (N, D), the guard's feature (``world_model.future_latent``: the forecaster's when the
        world model has one, else the rollout's last latent) under ``actions`` (N, K, A), default the
        recorded ones."""
        return self._batched(world_model, world_model.future_latent, actions, batch_size)

    def predicted_trajectory(
        self, world_model, actions: np.ndarray | None = None, batch_size: int = 256
    ) -> np.ndarray:
        """z_hat_{t+1} .. z_hat_{t+K} (N, K, D): the whole rollout under ``actions`` (N, K, A), default the
        recorded ones."""
        return self._batched(world_model, world_model.rollout, actions, batch_size)

    @torch.no_grad()
    def _batched(self, world_model, predict, actions: np.ndarray | None, batch_size: int) -> np.ndarray:
        """``predict(context, actions[, state])`` (a method of ``world_model``) over the attempts in batches,
        as float32 numpy."""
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
            z = predict(ctx, act) if state is None else predict(ctx, act, state)
            out.append(z.float().cpu().numpy())  # (B, [K,] D)
        return np.concatenate(out)

    def select(self, mask: np.ndarray) -> "AttemptFeatures":
        """The attempts where ``mask`` (N,) bool is True, or at integer positions ``mask``."""
        take = {name: getattr(self, name)[mask] for name in (*_ARRAYS, "failure_kind")}
        optional = {
            name: None if getattr(self, name) is None else getattr(self, name)[mask]
            for name in OPTIONAL_FIELDS
        }
        return AttemptFeatures(**take, **optional, metadata=dict(self.metadata))

    def labelled(self) -> "AttemptFeatures":
        """Only the attempts with a label."""
        return self.select(self.labels != UNLABELLED)

    # ----- I/O ---------------------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        """Writes features.safetensors + features.json into ``directory``."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {name: torch.from_numpy(np.ascontiguousarray(getattr(self, name))) for name in _ARRAYS}
        for name in _OPTIONAL:
            if getattr(self, name) is not None:
                tensors[name] = torch.from_numpy(np.ascontiguousarray(getattr(self, name)))
        save_file(tensors, str(directory / FEATURES_TENSORS))
        meta = {"metadata": self.metadata, "failure_kind": self.failure_kind.tolist()}
        if self.cause is not None:
            meta["cause"] = self.cause.tolist()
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
            future=tensors.get("future"),
            cause=np.array(meta["cause"], dtype=object) if "cause" in meta else None,
            metadata=meta["metadata"],
        )


def encode_labelled_attempts(
    world_model,
    source: DatasetSource,
    trigger: GripperTrigger,
    labels: LabelConfig,
    k_pre: int,
    horizon: int,
    batch_size: int = 16,
    device: str | torch.device | None = None,
    future: bool | Literal["last"] = False,
) -> AttemptFeatures:
    """The labelled attempts of one dataset (``find_attempts`` at the world model's C, with its action names),
    encoded by ``world_model`` (``AttemptFeatures.from_dataset``); unlabelled attempts are left out.

    Besides ``from_dataset``'s, ``metadata`` records what a guard fit on them checks its inputs against:
    ``action_range`` (the dataset's action min / max per dimension, robot units) and ``frame_shapes``
    (camera key -> [H, W] pixels, the world model's cameras).
    """
    n_context = int(world_model.config.n_context)
    names = world_model.config.action_feature_names or []
    found = find_attempts(source, trigger, labels, k_pre, n_context, horizon, action_names=names)
    dataset = found.dataset
    feats = AttemptFeatures.from_dataset(
        world_model, dataset, found.labelled(), batch_size, device, horizon, future=future
    )
    feats.metadata["action_range"] = {
        k: np.asarray(dataset.meta.stats["action"][k]).tolist() for k in ("min", "max")
    }
    feats.metadata["frame_shapes"] = {
        key: list(dataset.meta.features[key]["shape"][:2]) for key in world_model.camera_keys
    }
    return feats


@torch.no_grad()
def encode_episodes(
    world_model, dataset: LeRobotDataset, batch_size: int = 64, num_workers: int = 2
) -> EpisodeLatents:
    """Every frame of ``dataset`` encoded once by ``world_model`` (eval mode), with its normalised action.

    Frames are decoded by ``num_workers`` loader processes (0: in this process) in batches of ``batch_size``.
    """
    _check_cameras(world_model.camera_keys, dataset)
    columns = episode_columns(dataset, ["action"])
    episodes = sorted(columns)
    rows = np.concatenate([columns[ep]["row"] for ep in episodes])  # (N,) in episode, frame order
    frames = _FrameViews(dataset, rows, world_model.camera_keys, int(world_model.config.image_size))
    loader = torch.utils.data.DataLoader(frames, batch_size=batch_size, num_workers=num_workers)
    device = next(world_model.parameters()).device
    latents = [
        world_model.encode(images[:, None].to(device))[:, 0].float().cpu()  # (B, D)
        for images in tqdm(loader, desc=f"encode {Path(str(dataset.root)).name}", unit="batch")
    ]
    raw_actions = np.concatenate([columns[ep]["action"] for ep in episodes])  # (N, A)
    episode = np.concatenate([np.full(len(columns[ep]["row"]), ep) for ep in episodes])
    return EpisodeLatents(
        latents=torch.cat(latents),
        actions=torch.from_numpy(_normalise(world_model.normalize_actions, raw_actions)),
        episode=torch.from_numpy(episode.astype(np.int64)),
    )


class _FrameViews(torch.utils.data.Dataset):
    """Dataset rows -> (V, 3, size, size) views as the encoder sees them."""

    def __init__(self, dataset: LeRobotDataset, rows: np.ndarray, camera_keys: list[str], size: int):
        self.dataset, self.rows, self.camera_keys, self.size = dataset, rows, camera_keys, size

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, i: int) -> torch.Tensor:
        return _load_views(self.dataset, int(self.rows[i]), self.camera_keys, self.size)


def _causes(attempts: list[GraspAttempt]) -> np.ndarray | None:
    """(N,) causes of the attempts ("" where none), or None when no attempt has one."""
    if all(a.cause is None for a in attempts):
        return None
    return np.array([a.cause or "" for a in attempts], dtype=object)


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
def _encode_rows(
    world_model, dataset: LeRobotDataset, rows: list[np.ndarray], batch_size: int, device, desc: str
) -> np.ndarray:
    """Latents (N, T, D) of N equally long runs of dataset rows (T frames each), in batches of runs."""
    size = int(world_model.config.image_size)
    out = []
    for start in tqdm(range(0, len(rows), batch_size), desc=desc, unit="batch"):
        batch = rows[start : start + batch_size]
        frames = {
            int(r): _load_views(dataset, int(r), world_model.camera_keys, size) for r in np.unique(batch)
        }
        images = torch.stack(
            [torch.stack([frames[int(r)] for r in run]) for run in batch]
        )  # (B, T, V, 3, S, S)
        out.append(world_model.encode(images.to(device)).float().cpu().numpy())  # (B, T, D)
    return np.concatenate(out).astype(np.float32)


def _encode_future(
    world_model, dataset, attempts, columns, horizon, batch_size, device, last: bool = False
) -> np.ndarray:
    """(N, K, D) latents of frames t+1 .. t+K of every attempt, or (N, 1, D) of frame t+K alone (``last``); NaN
    for frames past the episode end."""
    rows, inside = [], []
    for a in attempts:
        episode_rows = columns[a.episode_index]["row"]
        frames = np.arange(
            a.anchor_frame + (horizon if last else 1), a.anchor_frame + horizon + 1
        )  # (K,) | (1,)
        inside.append(frames < len(episode_rows))
        rows.append(episode_rows[np.minimum(frames, len(episode_rows) - 1)])
    runs_per_batch = batch_size if last else max(1, batch_size // 4)
    future = _encode_rows(world_model, dataset, rows, runs_per_batch, device, "encode futures")
    future[~np.stack(inside)] = np.nan
    return future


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
