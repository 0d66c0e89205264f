"""Labelled attempt features of one evaluation split, from one or more LeRobot dataset roots."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from lerobot_contactguard.attempts.extract import DatasetSource
from lerobot_contactguard.attempts.labels import LabelConfig
from lerobot_contactguard.features import OPTIONAL_FIELDS, AttemptFeatures, encode_labelled_attempts
from lerobot_contactguard.robots.trigger import GripperTrigger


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


def load_split(
    roots: list[Path],
    world_model,
    trigger: GripperTrigger,
    k_pre: int,
    horizon: int,
    labels: LabelConfig,
    future: bool = False,
) -> AttemptFeatures:
    """The labelled attempts of every root of a split, encoded by `world_model` (`encode_labelled_attempts`
    per root); ``future`` also encodes the K frames after each anchor (the diagnostics' real future latents)."""
    return concat_features(
        [
            encode_labelled_attempts(
                world_model, DatasetSource(root=Path(r)), trigger, labels, k_pre, horizon, future=future
            )
            for r in roots
        ]
    )
