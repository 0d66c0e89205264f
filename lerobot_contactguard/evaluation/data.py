"""What an evaluation reads from disk: the labelled attempt features of each split (from one or more LeRobot
dataset roots), encoded by the guard's world model and by the baselines' other world models, and the check that
the test split is held out from the guard's probe."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lerobot_contactguard.attempts.dataset_files import name_episodes, shared_episodes
from lerobot_contactguard.attempts.extract import DatasetSource
from lerobot_contactguard.attempts.labels import LabelConfig
from lerobot_contactguard.evaluation.held_out import SPLIT_NAMES, Splits, episode_offsets
from lerobot_contactguard.features import OPTIONAL_FIELDS, AttemptFeatures, encode_labelled_attempts
from lerobot_contactguard.robots.trigger import GripperTrigger

if TYPE_CHECKING:
    from lerobot_contactguard.evaluation.evaluate import WorldModelVariant
    from lerobot_contactguard.guard import ContactGuard


def concat_features(parts: list[AttemptFeatures]) -> AttemptFeatures:
    """One AttemptFeatures over several datasets; episode indices are offset so that they stay distinct."""
    if len(parts) == 1:
        return parts[0]
    shifted, records = [], []
    for part, offset in zip(parts, episode_offsets(parts).tolist(), strict=True):
        shifted.append(dataclasses.replace(part, episode_index=part.episode_index + offset))
        records.append(
            {"root": part.metadata.get("dataset_root"), "attempts": len(part), "episode_offset": offset}
        )
    optional = OPTIONAL_FIELDS
    arrays = {
        f.name: np.concatenate([getattr(p, f.name) for p in shifted])
        for f in dataclasses.fields(AttemptFeatures)
        if f.name not in (*optional, "metadata")
    }
    for name in optional:
        present = [getattr(p, name) is not None for p in parts]
        arrays[name] = np.concatenate([getattr(p, name) for p in parts]) if all(present) else None
    metadata = {
        **parts[0].metadata,
        "dataset_roots": [p.metadata.get("dataset_root") for p in parts],
        "dataset_parts": records,  # evaluation.cross_fit.dataset_parts reads them
    }
    return AttemptFeatures(**arrays, metadata=metadata)


def load_split(
    sources: list[DatasetSource],
    world_model,
    trigger: GripperTrigger,
    k_pre: int,
    horizon: int,
    labels: LabelConfig,
    future: bool = False,
) -> AttemptFeatures:
    """The labelled attempts of every dataset of a split (a root and, optionally, its episodes), encoded by
    `world_model` (`encode_labelled_attempts` per dataset); ``future`` also encodes the K frames after each
    anchor (the diagnostics' real future latents)."""
    return concat_features(
        [
            encode_labelled_attempts(world_model, source, trigger, labels, k_pre, horizon, future=future)
            for source in sources
        ]
    )


def load_splits(
    sources: dict[str, list[DatasetSource]],
    world_model,
    guard: ContactGuard,
    labels: LabelConfig,
    future: bool = False,
) -> Splits:
    """Every split of ``sources`` (``test``, and ``train`` / ``val`` where given) as labelled attempts encoded
    by ``world_model`` with the guard's trigger, k_pre and K (``load_split``)."""
    k_pre, horizon = guard.config.k_pre, guard.config.horizon
    return Splits(
        **{
            name: load_split(sources[name], world_model, guard.trigger, k_pre, horizon, labels, future)
            for name in SPLIT_NAMES
            if sources.get(name)
        }
    )


def load_variants(
    checkpoints: dict[str, Path | None],
    sources: dict[str, list[DatasetSource]],
    guard: ContactGuard,
    labels: LabelConfig,
    future: bool = False,
    device: str = "cpu",
) -> list[WorldModelVariant]:
    """Baseline name -> another world model's checkpoint (single view, with state) or None: each loaded and
    encoded on the same splits, or the reason it is absent (its flag under ``--baselines.``)."""
    from lerobot_contactguard.evaluation.baselines import SINGLE_VIEW
    from lerobot_contactguard.evaluation.evaluate import WorldModelVariant
    from lerobot_contactguard.world_model import load_world_model

    variants = []
    for name, path in checkpoints.items():
        if path is None:
            flag = "single_view_world_model" if name == SINGLE_VIEW else "state_world_model"
            variants.append(WorldModelVariant(name, reason=f"no checkpoint given (--baselines.{flag})"))
            continue
        world_model = load_world_model(path, device=device)
        variants.append(
            WorldModelVariant(name, world_model, load_splits(sources, world_model, guard, labels, future))
        )
    return variants


def check_held_out(guard: ContactGuard, test: list[DatasetSource]) -> None:
    """Refuse test episodes that the guard's probe was fit or thresholded on: the same dataset root as its
    train or val split (guard.json records them) and a shared episode (every episode where either split names
    none, as guards written before the episodes were recorded do)."""
    fitted = guard.metadata.probe_training
    for source in test:
        for name in ("train", "val"):
            root = fitted.get(f"{name}_root")
            if not root:
                continue
            shared = shared_episodes((source.root, source.episodes), (root, fitted.get(f"{name}_episodes")))
            if shared:
                raise ValueError(
                    f"--test={source.root} reads episodes {name_episodes(shared)} of the guard's {name} split "
                    f"(guard.json probe_training.{name}_root and .{name}_episodes): those attempts are not held "
                    "out, so the report would overstate the guard. Pass the test split, or with one dataset "
                    "--test_episodes that the guard was not fit on."
                )
