"""Latency of a guard on this machine: the per-tick encoding and the per-decision rollout + probe."""

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from torch import Tensor

if TYPE_CHECKING:
    from .contact_guard import ContactGuard


def measure_latency(
    guard: "ContactGuard",
    observation: Mapping[str, Any],
    chunk: Tensor | np.ndarray,
    *,
    repeats: int = 20,
    warmup: int = 3,
) -> dict[str, float]:
    """Times the per-tick encoding (``observe``) and the per-decision rollout + probe (``check``).

    ``chunk`` must close the gripper within k_pre steps so that every ``check`` is scored. Returns mean,
    median and max milliseconds of each, over ``repeats`` calls after ``warmup``; resets the guard after.
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"`repeats` must be >= 1 and `warmup` >= 0, got {repeats} and {warmup}.")
    guard.reset()
    encode_ms, decide_ms = [], []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        guard.observe(observation)
        elapsed = (time.perf_counter() - start) * 1e3
        decision = guard.check(chunk)
        if decision.p_fail is None or decision.fail_safe:
            guard.reset()
            raise ValueError(f"measure_latency needs a chunk the guard scores; got: {decision.reason}")
        if i >= warmup:
            encode_ms.append(elapsed)
            decide_ms.append(decision.latency_ms)
    guard.reset()
    result: dict[str, float] = {"repeats": repeats}
    for name, values in (("encode", encode_ms), ("decision", decide_ms)):
        result |= {f"{name}_ms_mean": float(np.mean(values)), f"{name}_ms_median": float(np.median(values))}
        result[f"{name}_ms_max"] = float(np.max(values))
    return result
