"""Do the guard's approximate paths change its verdicts? P(fail) of every grasp attempt of a dataset through
the real :class:`ContactGuard` (``observe`` the C frames ending at the anchor, ``check`` the recorded chunk
from the anchor), once per (encode_path, rollout_path), against the exact ``("fp32", "fp32")`` guard.

    rows = path_agreement("outputs/demo/fit", "outputs/demo/simulate/probe_test", [("int8", "compiled")])

Each row: the paths (requested and active), attempts scored by both, the path's fail-safe decisions (every
guard is loaded as saved, with its action range and frame shapes), the largest and mean
|P(fail) - P_fp32(fail)|, and the verdicts (abort/pass at the guard's tau) that differ from the exact guard's.
"""

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch

from .attempts import DatasetSource, LabelConfig, find_attempts
from .attempts.extract import episode_columns
from .guard import ContactGuard

EXACT = ("fp32", "fp32")
UNLABELLED = LabelConfig(source="none")


def path_agreement(
    guard_dir: str | Path,
    dataset_root: str | Path,
    paths: Sequence[tuple[str, str]],
    max_attempts: int | None = None,
    device: str = "cpu",
) -> list[dict]:
    """One row per (encode_path, rollout_path) in ``paths`` (the exact pair first, as the reference)."""
    reference = ContactGuard.from_pretrained(
        guard_dir, device=device, encode_path="fp32", rollout_path="fp32"
    )
    guards = {EXACT: reference}
    for encode_path, rollout_path in paths:
        if (encode_path, rollout_path) not in guards:  # as saved (ranges, frame shapes), on other paths
            guards[(encode_path, rollout_path)] = ContactGuard.from_pretrained(
                guard_dir, device=device, encode_path=encode_path, rollout_path=rollout_path
            )
    p_fail: dict[tuple[str, str], list[float]] = {key: [] for key in guards}
    for observations, chunk in attempt_inputs(reference, dataset_root, max_attempts):
        for key, guard in guards.items():
            guard.reset()
            for observation in observations:
                guard.observe(observation)
            decision = guard.check(chunk)
            p_fail[key].append(np.nan if decision.p_fail is None or decision.fail_safe else decision.p_fail)
    tau = reference.tau
    ref = np.asarray(p_fail[EXACT])
    rows = []
    for key, guard in guards.items():
        values = np.asarray(p_fail[key])
        scored = np.isfinite(values) & np.isfinite(ref)
        change = np.abs(values - ref)[scored]
        flips = int(np.sum((values[scored] > tau) != (ref[scored] > tau)))
        rows.append(
            {
                "benchmark": "agreement",
                "encode_path": key[0],
                "rollout_path": key[1],
                "active": f"{guard.active_paths['encode']}/{guard.active_paths['rollout']}",
                "attempts": len(values),
                "scored": int(scored.sum()),
                "fail_safe": int(np.isnan(values).sum()),
                "p_fail_change_max": float(change.max()) if change.size else float("nan"),
                "p_fail_change_mean": float(change.mean()) if change.size else float("nan"),
                "verdict_flips": flips,
                "tau": tau,
            }
        )
    return rows


def attempt_inputs(
    guard: ContactGuard, dataset_root: str | Path, max_attempts: int | None = None
) -> Iterator[tuple[list[dict[str, torch.Tensor]], np.ndarray]]:
    """Per grasp attempt of the dataset (the guard's trigger, k_pre, C and K): the C observations ending at
    the anchor (camera key -> (3, H, W) float) and the recorded chunk (K, A) in robot units from the anchor."""
    n_context, horizon = int(guard.world_model.config.n_context), guard.config.horizon
    source = DatasetSource(root=Path(dataset_root))
    found = find_attempts(source, guard.trigger, UNLABELLED, guard.config.k_pre, n_context, horizon)
    dataset = found.dataset
    columns = episode_columns(dataset, ["action"])
    for attempt in found.attempts[:max_attempts]:
        episode = columns[attempt.episode_index]
        rows = episode["row"][attempt.anchor_frame - n_context + 1 : attempt.anchor_frame + 1]
        observations = []
        for row in rows:
            item = dataset[int(row)]
            observations.append({key: item[key] for key in guard.camera_keys})
        yield observations, episode["action"][attempt.anchor_frame : attempt.anchor_frame + horizon]
