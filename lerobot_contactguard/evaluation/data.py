"""Labelled attempt features of one evaluation split, from one or more LeRobot dataset roots."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts.extract import extract_attempts
from lerobot_contactguard.attempts.labels import LabelConfig, label_attempts
from lerobot_contactguard.features import OPTIONAL_FIELDS, AttemptFeatures, check_action_names
from lerobot_contactguard.robots.trigger import GripperTrigger

logger = logging.getLogger(__name__)


def concat_features(parts: list[AttemptFeatures]) -> AttemptFeatures:
    """One AttemptFeatures over several datasets; episode indices are offset so that they stay distinct."""
    if len(parts) == 1:
        return parts[0]
    offset, shifted = 0, []
    for part in parts:
        shifted.append(dataclasses.replace(part, episode_index=part.episode_index + offset))
        offset += int(part.episode_index.max()) + 1
    optional = OPTIONAL_FIELDS
    arrays = {
        f.name: np.concatenate([getattr(p, f.name) for p in shifted])
        for f in dataclasses.fields(AttemptFeatures)
        if f.name not in (*optional, "metadata")
    }
    for name in optional:
        present = [getattr(p, name) is not None for p in parts]
        arrays[name] = np.concatenate([getattr(p, name) for p in parts]) if all(present) else None
    metadata = {**parts[0].metadata, "dataset_roots": [p.metadata.get("dataset_root") for p in parts]}
    return AttemptFeatures(**arrays, metadata=metadata)


def load_root(
    root: Path,
    world_model,
    trigger: GripperTrigger,
    k_pre: int,
    horizon: int,
    labels: LabelConfig,
    future: bool = False,
) -> AttemptFeatures:
    """Extract, label and encode the attempts of one dataset; only labelled attempts are kept. ``future``
    also encodes the K frames after each anchor (the diagnostics' real future latents)."""
    dataset = LeRobotDataset(f"local/{Path(root).name}", root=root)
    check_action_names(dataset, world_model)
    attempts, skipped = extract_attempts(dataset, trigger, k_pre, int(world_model.config.n_context), horizon)
    for miss in skipped:
        logger.info("%s: closure skipped: %s", root, miss)
    if not attempts:
        raise ValueError(
            f"no grasp attempts found in {root} ({len(skipped)} closures skipped as too close to an episode "
            f"edge or never opened): check the guard's trigger, k_pre={k_pre} and horizon={horizon}"
        )
    attempts = [a for a in label_attempts(attempts, dataset, labels, trigger) if a.label is not None]
    if not attempts:
        raise ValueError(f"none of the attempts in {root} has a label from source {labels.source!r}")
    logger.info("%s: %d labelled attempts, %d closures skipped", root, len(attempts), len(skipped))
    return AttemptFeatures.from_dataset(world_model, dataset, attempts, horizon=horizon, future=future)


def load_split(
    roots: list[Path],
    world_model,
    trigger: GripperTrigger,
    k_pre: int,
    horizon: int,
    labels: LabelConfig,
    future: bool = False,
) -> AttemptFeatures:
    """The labelled attempts of every root of a split, encoded by `world_model`."""
    return concat_features(
        [load_root(r, world_model, trigger, k_pre, horizon, labels, future) for r in roots]
    )
