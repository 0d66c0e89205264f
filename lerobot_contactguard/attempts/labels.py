"""Labels for grasp attempts (1 = failure): simulator outcomes, a dataset field, a file, or weak gripper cues.

Sources:
- ``sim``: ``meta/contactguard_attempts.jsonl`` of a dataset written by ``contactguard-sim`` (one row per
  attempt: episode_index, attempt_index, closure_frame, label, failure_kind, perturbation, perturbation_mode);
  rows are matched to attempts by episode and closure frame (within ``closure_tolerance`` frames); the
  perturbation mode becomes the attempt's ``cause``.
- ``episode_field``: a dataset feature such as ``episode_success`` (per frame, or a column of
  ``meta/episodes``); its value at the last frame before the episode's next closure (or episode end) is the
  outcome of the attempt. ``field_means="success"``: nonzero = success.
- ``file``: CSV or JSON (list of objects, or JSON lines) with ``episode_index``, ``attempt_index`` and either
  ``label`` (1 = failure) or ``outcome`` (``success``/``failure``); optional ``failure_kind`` and ``cause``
  (what the attempt was set up to test, e.g. ``off_centre``: evaluation reports its AUC within each cause).
- ``weak``: after a commanded close, a lasting gap between the commanded and the measured opening (the
  gripper's dimension of ``observation.state``) means an object is held: success. Marked ``weak=True``.
"""

import csv
import dataclasses
import json
import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts.extract import GraspAttempt, episode_columns
from lerobot_contactguard.robots.trigger import GripperTrigger

logger = logging.getLogger(__name__)

LABEL_SOURCES = ("sim", "episode_field", "file", "weak", "none")
SIM_ATTEMPTS_FILE = "meta/contactguard_attempts.jsonl"


@dataclass
class WeakLabelConfig:
    """Weak labels from the gripper's own command and measurement.

    Gaps and tolerances are fractions of the episode's commanded gripper range (max - min), so one setting
    serves 0..1 and 0..100 grippers.

    Attributes:
        state_key: feature holding the measured gripper opening. Default ``observation.state``.
        min_gap: smallest lasting (measured - commanded) opening gap that means "held", as a fraction of the
            commanded range. Default 0.1 (6.8 mm on a Piper).
        settle_frames: consecutive closed-command frames over which the measurement must be still and the gap
            held (frames). Default 5.
        settle_tol: largest spread (max - min) of the measurement over those frames that counts as still, as a
            fraction of the commanded range. Default 0.02.
        max_window_s: how long after the closure to look (seconds); the window also ends when the command
            opens again. Default 3.0.
    """

    state_key: str = "observation.state"
    min_gap: float = 0.1
    settle_frames: int = 5
    settle_tol: float = 0.02
    max_window_s: float = 3.0

    def __post_init__(self) -> None:
        if not 0 < self.min_gap < 1:
            raise ValueError(f"`min_gap` is a fraction of the gripper range in (0, 1), got {self.min_gap!r}.")
        if not 0 < self.settle_tol < 1:
            raise ValueError(
                f"`settle_tol` is a fraction of the gripper range in (0, 1), got {self.settle_tol!r}."
            )
        if not isinstance(self.settle_frames, int) or self.settle_frames < 2:
            raise ValueError(f"`settle_frames` must be an integer >= 2, got {self.settle_frames!r}.")
        if self.max_window_s <= 0:
            raise ValueError(f"`max_window_s` must be > 0 seconds, got {self.max_window_s!r}.")


@dataclass
class LabelConfig:
    """Where attempt labels come from (``--labels.source=weak``).

    Attributes:
        source: ``sim``, ``episode_field``, ``file``, ``weak`` or ``none`` (unlabelled). Default ``weak``.
        field: dataset feature for ``episode_field``. Default ``episode_success``.
        field_means: ``success`` (nonzero = success) or ``failure`` (nonzero = failure). Default ``success``.
        path: CSV/JSON label file for ``file``; for ``sim``, an attempts JSONL other than the dataset's own.
        closure_tolerance: for ``sim``, largest |closure frame difference| to match a row (frames). Default 2.
        weak: settings of the ``weak`` source.
    """

    source: str = "weak"
    field: str = "episode_success"
    field_means: str = "success"
    path: Path | None = None
    closure_tolerance: int = 2
    weak: WeakLabelConfig = dataclasses.field(default_factory=WeakLabelConfig)

    def __post_init__(self) -> None:
        if self.source not in LABEL_SOURCES:
            raise ValueError(f"Unknown label source {self.source!r}; choose one of {list(LABEL_SOURCES)}.")
        if self.field_means not in ("success", "failure"):
            raise ValueError(f"`field_means` must be 'success' or 'failure', got {self.field_means!r}.")
        if self.source == "file" and self.path is None:
            raise ValueError("Label source 'file' needs `path` (a CSV or JSON file).")
        if self.closure_tolerance < 0:
            raise ValueError(f"`closure_tolerance` must be >= 0 frames, got {self.closure_tolerance!r}.")


def label_attempts(
    attempts: list[GraspAttempt],
    dataset: LeRobotDataset,
    config: LabelConfig,
    trigger: GripperTrigger,
) -> list[GraspAttempt]:
    """Copies of ``attempts`` with ``label``/``label_source``/``weak``/``failure_kind`` filled.

    Attempts the source has no label for keep ``label=None``.
    """
    if config.source == "none":
        return list(attempts)
    if config.source == "weak":
        return weak_labels(attempts, dataset, trigger, config.weak)
    if config.source == "episode_field":
        return field_labels(attempts, dataset, config.field, config.field_means)
    episodes = {int(e) for e in dataset.meta.episodes["episode_index"]}
    if config.source == "file":
        rows = read_label_file(Path(config.path))
        return _apply_rows(attempts, rows, episodes, "file", Path(config.path), match_closure=None)
    path = Path(config.path) if config.path is not None else Path(dataset.root) / SIM_ATTEMPTS_FILE
    rows = read_label_file(path)
    return _apply_rows(attempts, rows, episodes, "sim", path, match_closure=config.closure_tolerance)


# ----- files -----------------------------------------------------------------------------------------
def read_label_file(path: Path) -> list[dict]:
    """Rows of a CSV, JSON (list) or JSON-lines label file, each with an integer ``label`` (1 = failure).

    A label that is not exactly 0 or 1, an index that is not an integer, and two rows for one
    (episode_index, attempt_index) are errors naming the file and the rows."""
    if not path.is_file():
        raise FileNotFoundError(f"Label file {path} does not exist.")
    text = path.read_text()
    if path.suffix.lower() == ".csv":
        rows = [(f"row {i} (line {i + 2})", row) for i, row in enumerate(csv.DictReader(text.splitlines()))]
    elif text.lstrip().startswith("["):
        items = _json(text, path, "the file")
        if not isinstance(items, list):
            raise ValueError(f"{path}: a JSON label file must be a list of objects.")
        rows = [(f"item {i}", row) for i, row in enumerate(items)]
    else:
        lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
        rows = [(f"row {i} (line {n})", _json(line, path, f"line {n}")) for i, (n, line) in enumerate(lines)]
    out = [_normalise_row(row, path, where) for where, row in rows]
    _refuse_duplicates(out, [where for where, _ in rows], path)
    return out


def _json(text: str, path: Path, where: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: {where} is not valid JSON ({err}).") from err


def _refuse_duplicates(rows: list[dict], where: list[str], path: Path) -> None:
    first: dict[tuple[int, int], int] = {}
    for i, row in enumerate(rows):
        key = (row["episode_index"], row["attempt_index"])
        if key in first:
            j = first[key]
            same = "the same label" if rows[j]["label"] == row["label"] else "conflicting labels"
            raise ValueError(
                f"{path}: {where[j]} and {where[i]} both label episode {key[0]} attempt {key[1]} "
                f"({same} {rows[j]['label']} and {row['label']}); keep one row per attempt."
            )
        first[key] = i


def _integer(value, path: Path, where: str, column: str) -> int:
    """An integer cell (``3``, ``"3"``, ``3.0``); anything else names the file, row and column."""
    try:
        number = float(str(value).strip()) if not isinstance(value, int | float) else float(value)
    except ValueError:
        number = math.nan
    if isinstance(value, bool) or not math.isfinite(number) or number != int(number):
        raise ValueError(f"{path}: {where} has {column} {value!r}; expected an integer.")
    return int(number)


def _normalise_row(row: dict, path: Path, where: str) -> dict:
    if not isinstance(row, dict):
        raise ValueError(f"{path}: {where} is {type(row).__name__}, expected an object with named columns.")
    for key in ("episode_index", "attempt_index"):
        if row.get(key) in (None, ""):
            raise KeyError(f"{path}: {where} has no {key!r} value (columns: {sorted(row)}).")
    if row.get("label") not in (None, ""):
        label = row["label"]
        if str(label).strip() not in ("0", "1", "0.0", "1.0") or isinstance(label, bool):
            raise ValueError(
                f"{path}: {where} has label {label!r}; labels are exactly 1 = failure or 0 = success."
            )
        label = int(float(label))
    elif row.get("outcome") not in (None, ""):
        outcome = str(row["outcome"]).strip().lower()
        if outcome not in ("success", "failure"):
            raise ValueError(f"{path}: {where} has outcome {row['outcome']!r}; use 'success' or 'failure'.")
        label = int(outcome == "failure")
    else:
        raise KeyError(
            f"{path}: {where} has neither a 'label' nor an 'outcome' value (columns: {sorted(row)})."
        )
    kind = row.get("failure_kind") or None
    closure = row.get("closure_frame")
    return {
        "episode_index": _integer(row["episode_index"], path, where, "episode_index"),
        "attempt_index": _integer(row["attempt_index"], path, where, "attempt_index"),
        "closure_frame": None if closure in (None, "") else _integer(closure, path, where, "closure_frame"),
        "label": label,
        "failure_kind": kind,
        "cause": row.get("cause") or row.get("perturbation_mode") or None,
    }


def _apply_rows(
    attempts: list[GraspAttempt],
    rows: list[dict],
    episodes: set[int],
    source: str,
    path: Path,
    match_closure: int | None,
) -> list[GraspAttempt]:
    """Label attempts from rows keyed by (episode, attempt), or matched by closure frame for ``sim``."""
    missing = sorted({r["episode_index"] for r in rows} - episodes)
    if missing:
        raise ValueError(
            f"{path} labels episodes {missing} that the dataset does not have (it has {sorted(episodes)})."
        )
    out, used = [], set()
    for att in attempts:
        row = _find_row(att, rows, match_closure)
        if row is None:
            out.append(att)
            continue
        used.add(id(row))
        kind = row["failure_kind"] if row["label"] == 1 else None
        cause = row.get("cause")
        out.append(
            replace(att, label=row["label"], label_source=source, weak=False, failure_kind=kind, cause=cause)
        )
    unused = [(r["episode_index"], r["attempt_index"]) for r in rows if id(r) not in used]
    if unused:
        logger.warning(
            "%s: %d label rows match no extracted attempt (episode, attempt): %s",
            path,
            len(unused),
            unused[:10],
        )
    return out


def _find_row(att: GraspAttempt, rows: list[dict], tolerance: int | None) -> dict | None:
    same_episode = [r for r in rows if r["episode_index"] == att.episode_index]
    if tolerance is None or any(r["closure_frame"] is None for r in same_episode):
        return next((r for r in same_episode if r["attempt_index"] == att.attempt_index), None)
    near = [r for r in same_episode if abs(r["closure_frame"] - att.closure_frame) <= tolerance]
    return min(near, key=lambda r: abs(r["closure_frame"] - att.closure_frame), default=None)


# ----- a dataset field -------------------------------------------------------------------------------
def field_labels(
    attempts: list[GraspAttempt], dataset: LeRobotDataset, field_name: str, field_means: str
) -> list[GraspAttempt]:
    """Labels from a per-frame feature (read before the next closure) or a ``meta/episodes`` column."""
    if field_name in dataset.features:
        values = {
            ep: cols[field_name].reshape(len(cols["row"]), -1)[:, 0]
            for ep, cols in episode_columns(dataset, [field_name]).items()
        }
    elif field_name in dataset.meta.episodes.column_names:
        meta = dataset.meta.episodes
        values = {
            int(e): np.asarray([v]) for e, v in zip(meta["episode_index"], meta[field_name], strict=True)
        }
    else:
        raise KeyError(
            f"Label field {field_name!r} is neither a feature of {dataset.root} ({sorted(dataset.features)}) "
            f"nor a column of its meta/episodes."
        )
    out = []
    for att in attempts:
        series = values[att.episode_index]  # (T,) or (1,)
        frame = min(_window_end(att, attempts, len(series)), len(series) - 1)
        value = series[frame]
        if not (np.isfinite(value) and float(value) in (0.0, 1.0)):
            where = f"frame {frame}" if field_name in dataset.features else "meta/episodes"
            raise ValueError(
                f"{dataset.root}: label field {field_name!r} is {value!r} in episode {att.episode_index} "
                f"({where}); expected 0 or 1 (1 = {field_means})."
            )
        is_failure = bool(value) if field_means == "failure" else not bool(value)
        out.append(replace(att, label=int(is_failure), label_source="episode_field", weak=False))
    return out


def _window_end(att: GraspAttempt, attempts: list[GraspAttempt], n_frames: int) -> int:
    """Last frame before the episode's next attempt closes, else the episode's last frame."""
    later = [
        a.closure_frame
        for a in attempts
        if a.episode_index == att.episode_index and a.closure_frame > att.closure_frame
    ]
    return min(later) - 1 if later else n_frames - 1


# ----- weak labels from the gripper ------------------------------------------------------------------
def weak_labels(
    attempts: list[GraspAttempt],
    dataset: LeRobotDataset,
    trigger: GripperTrigger,
    config: WeakLabelConfig,
) -> list[GraspAttempt]:
    """Weak labels: success iff the measured opening settles while held apart from the closed command."""
    state_dim = _state_dims(dataset, trigger, config.state_key)
    cols = episode_columns(dataset, ["action", config.state_key])
    window = max(round(config.max_window_s * dataset.fps), config.settle_frames)
    out = []
    for att in attempts:
        ep = cols[att.episode_index]
        dim = att.gripper if att.gripper is not None else trigger.gripper_indices[0]
        label = weak_label(
            ep["action"][:, dim],
            ep[config.state_key][:, state_dim[dim]],
            att.closure_frame,
            trigger,
            config,
            window,
        )
        out.append(
            replace(att, label=label, label_source=None if label is None else "weak", weak=label is not None)
        )
    return out


def weak_label(
    command: np.ndarray,
    measured: np.ndarray,
    closure_frame: int,
    trigger: GripperTrigger,
    config: WeakLabelConfig,
    window: int,
) -> int | None:
    """1 = failure, 0 = success, None = too few closed frames after ``closure_frame`` to tell.

    ``command`` and ``measured`` (T,) are one gripper's commanded and measured opening over the episode.
    """
    span = float(np.ptp(command)) or 1.0
    sign = 1.0 if trigger.closed_below else -1.0
    seg = slice(closure_frame, min(closure_frame + window, len(command)))
    cmd, meas = command[seg], measured[seg]  # (W,), (W,)
    closed = trigger.is_closed(cmd)
    reopened = np.flatnonzero(~closed)
    n_closed = int(reopened[0]) if len(reopened) else len(cmd)  # closed stretch from the closure on
    if n_closed < config.settle_frames:
        return None
    gap = sign * (meas[:n_closed] - cmd[:n_closed]) / span  # (n_closed,)
    for start in range(n_closed - config.settle_frames + 1):
        part = slice(start, start + config.settle_frames)
        if gap[part].min() >= config.min_gap and np.ptp(meas[part]) / span <= config.settle_tol:
            return 0
    return 1


def _state_dims(dataset: LeRobotDataset, trigger: GripperTrigger, state_key: str) -> dict[int, int]:
    """Action gripper dimension -> the state dimension measuring it (matched by name, else same index)."""
    if state_key not in dataset.features:
        raise KeyError(f"Weak labels need the measured gripper in {state_key!r}, which {dataset.root} lacks.")
    action_names = list(dataset.meta.names.get("action") or [])
    state_names = list(dataset.meta.names.get(state_key) or [])
    state_dim = dataset.features[state_key]["shape"][0]
    dims = {}
    for idx in trigger.gripper_indices:
        name = action_names[idx] if idx < len(action_names) else None
        dims[idx] = state_names.index(name) if name in state_names else idx
        if dims[idx] >= state_dim:
            raise ValueError(
                f"Gripper action dim {idx} ({name}) has no counterpart in {state_key} ({state_dim} values)."
            )
    return dims
