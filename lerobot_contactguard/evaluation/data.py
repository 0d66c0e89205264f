"""What an evaluation reads from disk: the labelled attempt features of each split (from one or more LeRobot
dataset roots), encoded by the guard's world model and by the baselines' other world models, and the check that
the test split is held out from the guard's probe."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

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


def load_splits(
    roots: dict[str, list[Path]], world_model, guard: ContactGuard, labels: LabelConfig, future: bool = False
) -> Splits:
    """Every split of ``roots`` (``test``, and ``train`` / ``val`` where given) as labelled attempts encoded by
    ``world_model`` with the guard's trigger, k_pre and K (``load_split``)."""
    k_pre, horizon = guard.config.k_pre, guard.config.horizon
    return Splits(
        **{
            name: load_split(roots[name], world_model, guard.trigger, k_pre, horizon, labels, future)
            for name in SPLIT_NAMES
            if roots.get(name)
        }
    )


def load_variants(
    checkpoints: dict[str, Path | None],
    roots: dict[str, list[Path]],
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
            WorldModelVariant(name, world_model, load_splits(roots, world_model, guard, labels, future))
        )
    return variants


def check_held_out(guard: ContactGuard, test_roots: list[Path]) -> None:
    """Refuse a test root that the guard's probe was fit or thresholded on (guard.json records them)."""
    fitted = guard.metadata.probe_training
    used = {name: fitted.get(f"{name}_root") for name in ("train", "val")}
    for root in test_roots:
        for name, other in used.items():
            if other and Path(other).resolve() == Path(root).resolve():
                raise ValueError(
                    f"--test={root} is the guard's {name} split (guard.json probe_training.{name}_root): its "
                    "attempts are not held out, so the report would overstate the guard; pass the test split."
                )
