"""Grasp attempts of a LeRobot dataset: closures found by a trigger, with an anchor k_pre frames before."""

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts.dataset_files import check_local_dataset
from lerobot_contactguard.robots.trigger import GripperTrigger


@dataclass(frozen=True)
class GraspAttempt:
    """One gripper closure usable as a labelled example (frames are episode-relative).

    Attributes:
        episode_index: the dataset's episode index.
        attempt_index: order of this closure among the episode's armed closures (0-based, skipped ones
            included, so label files can name attempts independently of k_pre and K).
        closure_frame: T_g, first frame whose gripper command is past the closure threshold.
        anchor_frame: t = T_g - k_pre, the frame the probe is read at.
        label: 1 = failure, 0 = success, None = not labelled (yet).
        label_source: where the label came from (``sim``, ``episode_field``, ``file``, ``weak``) or None.
        weak: True for labels inferred automatically from the gripper.
        failure_kind: failure category where the label source gives one, else None.
        cause: what the attempt was set up to test, where the label source records it (the simulated
            benchmark's perturbation mode, a label file's ``cause`` column), else None; for either outcome.
        gripper: action dimension of the gripper that closed (the first one if several closed together).
    """

    episode_index: int
    attempt_index: int
    closure_frame: int
    anchor_frame: int
    label: int | None = None
    label_source: str | None = None
    weak: bool = False
    failure_kind: str | None = None
    cause: str | None = None
    gripper: int | None = None

    def to_dict(self) -> dict:
        """JSON-ready row."""
        return asdict(self)


@dataclass
class DatasetSource:
    """A local LeRobot dataset.

    Attributes:
        root: dataset folder (with meta/info.json).
        repo_id: the dataset's Hub repo id, recorded in the guard's model card (only a name here; nothing is
            downloaded); None: the card names no dataset. Default None.
        episodes: episode indices to use; None = all.
    """

    root: Path | None = None
    repo_id: str | None = None
    episodes: list[int] | None = None

    def load(self) -> LeRobotDataset:
        """The dataset, read from ``root`` (offline), after checking its files (``check_local_dataset``)."""
        if self.root is None:
            raise FileNotFoundError(
                "No dataset root given (expected --<split>.root=DIR with meta/info.json)."
            )
        check_local_dataset(Path(self.root), self.episodes)
        repo_id = self.repo_id or f"local/{Path(self.root).name}"
        return LeRobotDataset(repo_id, root=Path(self.root), episodes=self.episodes)


class SkippedClosure(NamedTuple):
    """A closure that is not an attempt: (episode, closure_frame, reason)."""

    episode_index: int
    closure_frame: int
    reason: str


def episode_columns(dataset: LeRobotDataset, keys: list[str]) -> dict[int, dict[str, np.ndarray]]:
    """Per-episode numpy arrays of the given per-frame columns, ordered by frame.

    Each episode also gets ``"row"`` (T,): positions to pass to ``dataset[row]``.
    """
    missing = [k for k in keys if k not in dataset.features]
    if missing:
        raise KeyError(
            f"Dataset {dataset.root} has no feature(s) {missing}; it has {sorted(dataset.features)}."
        )
    hf = dataset.hf_dataset.with_format("numpy")
    episodes = np.asarray(hf["episode_index"][:]).reshape(-1)  # (N,)
    frames = np.asarray(hf["frame_index"][:]).reshape(-1)  # (N,)
    columns = {k: np.asarray(hf[k][:]) for k in keys}  # each (N, ...)
    out = {}
    for ep in np.unique(episodes):
        rows = np.flatnonzero(episodes == ep)
        rows = rows[np.argsort(frames[rows], kind="stable")]
        out[int(ep)] = {"row": rows, **{k: v[rows] for k, v in columns.items()}}
    return out


def check_window(k_pre: int, n_context: int, horizon: int) -> None:
    """The one check of an attempt window (k_pre, C, K), made by every command before any work: the probe
    reads z_hat_{t+K} after the closure at t + k_pre, so K must exceed k_pre."""
    if not isinstance(k_pre, int) or k_pre < 0:
        raise ValueError(f"`k_pre` must be an integer >= 0 (frames), got {k_pre!r}.")
    if not isinstance(n_context, int) or n_context < 1:
        raise ValueError(f"`n_context` must be an integer >= 1 (frames), got {n_context!r}.")
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"`horizon` must be an integer >= 1 (actions), got {horizon!r}.")
    if horizon <= k_pre:
        raise ValueError(
            f"`horizon` (K={horizon}) must exceed `k_pre` ({k_pre}): the probe reads the latent K steps after "
            f"the anchor, which must lie after the closure k_pre steps ahead; e.g. --horizon={2 * k_pre}."
        )


def attempts_in_episode(
    episode_index: int,
    actions: np.ndarray,
    trigger: GripperTrigger,
    k_pre: int,
    n_context: int,
    horizon: int,
) -> tuple[list[GraspAttempt], list[SkippedClosure]]:
    """Attempts of one episode from its actions (T, A) in robot units."""
    n_frames = len(actions)
    attempts, skipped, seen = [], [], set()
    armed_index = 0
    for event in trigger.scan(actions):
        if event.frame in seen:  # two arms closing at the same frame: one attempt
            continue
        seen.add(event.frame)
        if not event.armed:
            where = "at the first frame" if event.frame == 0 else "without having been open"
            skipped.append(
                SkippedClosure(episode_index, event.frame, f"gripper {event.gripper} closed {where}")
            )
            continue
        anchor = event.frame - k_pre
        reason = None
        if anchor - (n_context - 1) < 0:
            reason = f"anchor {anchor} leaves fewer than {n_context - 1} history frames before it"
        elif anchor + horizon > n_frames:
            reason = f"{horizon} actions from anchor {anchor} run past the episode end ({n_frames} frames)"
        if reason is None:
            attempts.append(
                GraspAttempt(episode_index, armed_index, event.frame, anchor, gripper=event.gripper)
            )
        else:
            skipped.append(SkippedClosure(episode_index, event.frame, reason))
        armed_index += 1
    return attempts, skipped


def extract_attempts(
    dataset: LeRobotDataset,
    trigger: GripperTrigger,
    k_pre: int = 15,
    n_context: int = 3,
    horizon: int = 30,
) -> tuple[list[GraspAttempt], list[SkippedClosure]]:
    """Every grasp attempt of ``dataset`` (unlabelled) and the closures that could not be used.

    An attempt at closure T_g has its anchor t = T_g - k_pre and needs the C = ``n_context`` frames
    t-C+1 .. t and the K = ``horizon`` actions t .. t+K-1 inside its episode; otherwise it is skipped with a
    reason, as are closures that were never preceded by an open command (e.g. closed at frame 0).
    """
    check_window(k_pre, n_context, horizon)
    attempts, skipped = [], []
    for ep, cols in episode_columns(dataset, ["action"]).items():
        got, miss = attempts_in_episode(ep, cols["action"], trigger, k_pre, n_context, horizon)
        attempts += got
        skipped += miss
    return attempts, skipped
