"""The measurements of contactguard-bench: world-model throughput, rollout and guard latency, simulator throughput,
and how steadily each threshold rule fixes tau on a small validation split.

    result = run_benchmarks(BenchConfig(only=["rollout"], horizons=[30]))   # {"machine", "torch", "rows", ...}

Rows come from the functions in ``BENCHMARKS`` (each takes the config, returns a list of row dicts);
add a function there to add rows. Training throughput is the model's forward + backward + AdamW step
on synthetic batches (data loading excluded), in windows/s (one window = C context latents -> one
target; a sample holds L of them). Rollout latency: encode the newest frame's views, roll out K steps,
both, B = 1, for the modes in ``rollout_modes``: ``eager`` (the per-step loop, ``predict_next`` K times,
no_grad), ``rollout`` (float32, exact: batched action embedding and AdaLN modulation for all K, then the
flattened-weight loop under ``torch.inference_mode``), ``rollout_bf16`` (``rollout(dtype=torch.bfloat16)``,
approximate; its encode column is the encoder under bf16 autocast) and ``compiled`` (``world_model.fast``'s
AOTInductor step, float32 up to rounding order; compiled once, then cached). Each row has its ratio to
``eager`` at the same K, the achieved weight bandwidth (the predictor's weight bytes read per step x K /
time), the achieved GFLOP/s (FLOPs counted by ``torch.utils.flop_counter`` on the exact rollout; 1 multiply-
add = 2 FLOPs) and its largest relative latent error against ``rollout`` (||dz|| / ||z|| over the K steps).
``cpu_ms`` is the thread's CPU time: on a machine shared with other jobs, the wall time minus the waits.
Encode rows: every path of ``encode_paths`` on the newest frame's V views, with ratio to fp32, GFLOP/s
and relative latent error. Guard latency: ``guard.measure_latency`` on a ContactGuard over the rollout
model and a fitted probe (per-tick encode of the newest frame, per-decision rollout + probe at K =
``guard_horizon``), for every pair in ``guard_paths``, then ``guard_ticks`` ticks paced at ``guard_hz``
(observe + a scored check each tick) with the fraction that fit in one period.
Simulator: ``sim.benchmark.measure_generation_throughput`` (frames/s end to end). Threshold rows:
``bench_threshold`` (synthetic scores with a known best tau; no timing). Forecaster rows: ``bench_forecaster``
(each forecaster form on finished demos' training and validation attempts; no timing).
"""

import logging
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
import torch
from lerobot.configs.train import TrainPipelineConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from scipy.special import expit, logit
from scipy.stats import norm
from torch.utils.flop_counter import FlopCounterMode
from tqdm import tqdm

from lerobot_contactguard.configs import config_path
from lerobot_contactguard.probe import select_threshold
from lerobot_contactguard.robots.aloha_sim import (
    GRIPPER_ACTION_INDICES,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    JOINT_NAMES,
)
from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy
from lerobot_contactguard.world_model.fast import ENCODE_PATHS, ROLLOUT_PATHS, make_encoder, make_rollout

logger = logging.getLogger(__name__)
DEFAULT_FPS = 50.0  # the guard's control rate (the ALOHA sim's); latency does not depend on it


@dataclass
class BenchConfig:
    """Attributes:
    output: JSON file written (folders created). Default outputs/bench/world_model.json.
    train_configs: name -> lerobot-train JSON config whose policy is timed. Default the paper and CPU ones.
    train_steps: timed optimiser steps per configuration, after one warm-up step. Default 3.
    max_batch_size: cap on each configuration's batch size (memory: the paper's 64 x 8 frames x 3 views
        at 224 px does not fit a small machine; windows/s barely depends on it). Default 16.
    cameras: views per observation. Default 3.
    camera_size: side of the synthetic camera frames for training (pixels). Default 96.
    action_dim: action size (features). Default 14.
    horizons: rollout lengths K. Default 5, 15, 25, 30.
    rollout_image_size: side of the frames encoded for the latency rows (pixels). Default 224.
    repeats: timed calls per latency row (the median is reported). Default 20.
    threads: torch intra-op threads (None: torch's default). Default None.
    seed: torch seed. Default 0.
    only: benchmarks to run, by name (train, rollout, guard, sim, agreement, threshold, forecaster); None
        runs all.
        Default None.
    rollout_config: lerobot-train JSON config whose policy the rollout and guard rows use. Default the
        paper's.
    guard_horizon: the guard's K (rollout steps per decision). Default 30.
    guard_k_pre: the guard's k_pre (closure look-ahead, steps). Default 15.
    rollout_modes: rollout rows, from eager, rollout, rollout_bf16, compiled. Default all four.
    encode_paths: encode rows (``world_model.fast.ENCODE_PATHS``). Default fp32, bf16, int8.
    guard_paths: (encode_path, rollout_path) pairs of the guard rows. Default the exact default
        (fp32, fp32) and the fastest here (int8, compiled).
    guard_hz: camera rate of the paced guard loop (ticks per second). Default 30.
    guard_ticks: ticks of the paced guard loop. Default 60.
    agreement_guard: a guard directory (e.g. contactguard-fit's output) whose verdicts on
        ``agreement_data`` are compared across paths (``path_check.path_agreement``); None skips. Default None.
    agreement_data: the LeRobot dataset root of the attempts (the benchmark's test split). Default None.
    agreement_paths: the (encode_path, rollout_path) pairs compared with (fp32, fp32). Default each
        approximate path alone and the fastest pair.
    agreement_max_attempts: at most this many attempts (None: all). Default None.
    sim_episodes: episodes generated by the simulator benchmark. Default 4.
    sim_workers: simulator worker processes. Default 2.
    sim_image_size: simulator camera side (pixels). Default 96.
    threshold_draws: validation splits drawn per threshold row. Default 100.
    threshold_separations: separations d of the threshold rows' synthetic scores (failure logits ~ N(d, 1),
        success logits ~ N(0, 1); unitless). Default 1.0, 2.0.
    threshold_val_sizes: validation attempts per drawn split. Default 40 (the demo's), 80.
    threshold_failure_fraction: failures among them (fraction). Default 0.4.
    threshold_resamples: resamples of the bagged rule (``ProbeConfig.tau_resamples``). Default 300.
    forecaster_runs: contactguard-demo output folders whose forecaster forms are compared on their training
        and validation attempts (``evaluation/forecaster_study.py``); none skips. Default none.
    forecaster_gamma_scales: gamma scales of the kernel forecaster's rows (1 = the median heuristic).
        Default 0.25, 0.5, 1, 2, 4.
    forecaster_landmarks: landmarks of the kernel forecaster's rows. Default 1024.
    forecaster_segments: for each S, rows of the linear forecaster reading the mean action of each of the
        chunk's S parts, without and with the plan residual (``--forecaster.segments``). Default none.
    forecaster_distilled: add the rows of students distilled from the future-fit probe over every fitting
        window (``evaluation/distilled.py``): how much of the outcome the forecaster's inputs carry. Default
        False.
    forecaster_world_model_episodes: for each n, a row of the linear forecaster fit with only the first n
        episodes of the unlabelled world-model split (episodes; each labelled episode's windows kept).
        Default none.
    """

    output: Path = Path("outputs/bench/world_model.json")
    train_configs: dict[str, Path] = field(
        default_factory=lambda: {
            "cpu": config_path("contactguard_wm_cpu"),
            "paper": config_path("contactguard_wm_paper"),
        }
    )
    train_steps: int = 3
    max_batch_size: int = 16
    cameras: int = 3
    camera_size: int = 96
    action_dim: int = 14
    horizons: list[int] = field(default_factory=lambda: [5, 15, 25, 30])
    rollout_image_size: int = 224
    repeats: int = 20
    threads: int | None = None
    seed: int = 0
    only: list[str] | None = None
    rollout_config: Path = field(default_factory=lambda: config_path("contactguard_wm_paper"))
    guard_horizon: int = 30
    guard_k_pre: int = 15
    rollout_modes: list[str] = field(default_factory=lambda: list(ROLLOUT_MODES))
    encode_paths: list[str] = field(default_factory=lambda: list(ENCODE_PATHS))
    guard_paths: list[tuple[str, str]] = field(
        default_factory=lambda: [("fp32", "fp32"), ("int8", "compiled")]
    )
    guard_hz: float = 30.0
    guard_ticks: int = 60
    agreement_guard: Path | None = None
    agreement_data: Path | None = None
    agreement_paths: list[tuple[str, str]] = field(
        default_factory=lambda: [
            ("bf16", "fp32"),
            ("int8", "fp32"),
            ("fp32", "bf16"),
            ("fp32", "compiled"),
            ("int8", "compiled"),
        ]
    )
    agreement_max_attempts: int | None = None
    sim_episodes: int = 4
    sim_workers: int = 2
    sim_image_size: int = 96
    threshold_draws: int = 100
    threshold_separations: list[float] = field(default_factory=lambda: [1.0, 2.0])
    threshold_val_sizes: list[int] = field(default_factory=lambda: [40, 80])
    threshold_failure_fraction: float = 0.4
    threshold_resamples: int = 300
    forecaster_runs: list[Path] = field(default_factory=list)
    forecaster_gamma_scales: list[float] = field(default_factory=lambda: [0.25, 0.5, 1.0, 2.0, 4.0])
    forecaster_landmarks: int = 1024
    forecaster_segments: list[int] = field(default_factory=list)
    forecaster_distilled: bool = False
    forecaster_world_model_episodes: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in (
            "train_steps",
            "max_batch_size",
            "cameras",
            "camera_size",
            "action_dim",
            "rollout_image_size",
            "repeats",
            "guard_horizon",
            "sim_episodes",
            "sim_workers",
            "sim_image_size",
            "threshold_draws",
            "threshold_resamples",
            "forecaster_landmarks",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1, got {getattr(self, name)}.")
        if not self.horizons or min(self.horizons) < 1:
            raise ValueError(f"`horizons` must be positive rollout lengths, got {self.horizons}.")
        for name, values, choices in (
            ("rollout_modes", self.rollout_modes, ROLLOUT_MODES),
            ("encode_paths", self.encode_paths, ENCODE_PATHS),
            ("guard_paths", [e for e, _ in self.guard_paths], ENCODE_PATHS),
            ("guard_paths", [r for _, r in self.guard_paths], ROLLOUT_PATHS),
        ):
            if not set(values) <= set(choices):
                raise ValueError(
                    f"`{name}`: unknown {sorted(set(values) - set(choices))}; choose from {choices}."
                )
        if self.guard_hz <= 0 or self.guard_ticks < 1:
            raise ValueError(
                f"`guard_hz` must be > 0 and `guard_ticks` >= 1, got {self.guard_hz}, {self.guard_ticks}."
            )
        if not 0 < self.threshold_failure_fraction < 1:
            raise ValueError(
                f"`threshold_failure_fraction` must be in (0, 1), got {self.threshold_failure_fraction}."
            )
        if not self.threshold_val_sizes or any(
            min(round(n * self.threshold_failure_fraction), n - round(n * self.threshold_failure_fraction))
            < 2
            for n in self.threshold_val_sizes
        ):
            raise ValueError(
                f"`threshold_val_sizes` {self.threshold_val_sizes} must each give >= 2 attempts of both classes "
                f"at failure fraction {self.threshold_failure_fraction}."
            )
        if any(g <= 0 for g in self.forecaster_gamma_scales):
            raise ValueError(f"`forecaster_gamma_scales` must be > 0, got {self.forecaster_gamma_scales}.")
        if any(not isinstance(n, int) or n < 1 for n in self.forecaster_segments):
            raise ValueError(
                f"`forecaster_segments` must be integers >= 1 (parts of the chunk), got {self.forecaster_segments}."
            )
        if any(not isinstance(n, int) or n < 0 for n in self.forecaster_world_model_episodes):
            raise ValueError(
                "`forecaster_world_model_episodes` must be integers >= 0 (episodes), got "
                f"{self.forecaster_world_model_episodes}."
            )
        if self.guard_k_pre < 0:
            raise ValueError(f"`guard_k_pre` must be >= 0, got {self.guard_k_pre}.")
        if self.only is not None:
            unknown = sorted(set(self.only) - set(BENCHMARK_NAMES))
            if unknown or not self.only:
                raise ValueError(f"`only`: unknown benchmark(s) {unknown}; choose from {BENCHMARK_NAMES}.")
        for name, path in self.train_configs.items():
            if not Path(path).is_file():
                raise FileNotFoundError(f"train_configs['{name}']: {path} does not exist.")
        if not Path(self.rollout_config).is_file():
            raise FileNotFoundError(f"rollout_config: {self.rollout_config} does not exist.")


def _policy_config(path: Path, cfg: BenchConfig) -> ContactGuardWMConfig:
    """The policy section of a lerobot-train JSON config, with synthetic features and the CPU device."""
    with draccus.config_type("json"):
        train = draccus.parse(TrainPipelineConfig, str(path), args=["--policy.device=cpu"])
    policy = train.policy
    if not isinstance(policy, ContactGuardWMConfig):
        raise ValueError(f"{path}: policy type is '{policy.type}', expected 'contactguard_wm'.")
    size = cfg.camera_size
    policy.input_features = {
        f"observation.images.cam{i}": PolicyFeature(FeatureType.VISUAL, (3, size, size))
        for i in range(cfg.cameras)
    }
    policy.output_features = {"action": PolicyFeature(FeatureType.ACTION, (cfg.action_dim,))}
    if cfg.action_dim == len(JOINT_NAMES):  # the ALOHA sim's names, for the guard's trigger
        policy.action_feature_names = list(JOINT_NAMES)
    else:
        policy.action_feature_names = [f"a{i}" for i in range(cfg.action_dim)]
    policy.batch_size = train.batch_size  # carried for the benchmark only
    return policy


def _timed(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn`` in milliseconds, after one warm-up call."""
    return _timed_cpu(fn, repeats)[0]


def _timed_cpu(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this thread for ``fn`` (ms), after one warm-up call."""
    fn()
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.thread_time()
        fn()
        times.append(time.perf_counter() - start)
        cpu.append(time.thread_time() - start_cpu)
    return 1e3 * statistics.median(times), 1e3 * statistics.median(cpu)


def _flops(fn: Callable[[], object]) -> int:
    """FLOPs of one call (matrix products, attention, convolutions; 2 per multiply-add)."""
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops()


def _weight_bytes_per_step(policy: ContactGuardWMPolicy, itemsize: int) -> int:
    """Bytes of the predictor weights one rollout step reads (blocks and head, at ``itemsize`` each)."""
    weights = policy.predictor.rollout_weights()
    return itemsize * sum(t.numel() for t in (*(t for b in weights.blocks for t in b), *weights.head))


def _sig(x: float, digits: int = 3) -> float:
    """``x`` rounded to ``digits`` significant figures (a rate of a tiny model stays above zero)."""
    return float(f"{x:.{digits}g}")


def _rel_error(z: torch.Tensor, ref: torch.Tensor) -> float:
    """Largest ||z - ref|| / ||ref|| over the rows (latents) of ``ref``."""
    return float(((z.float() - ref).norm(dim=-1) / ref.norm(dim=-1).clamp_min(1e-12)).max())


def bench_training(cfg: BenchConfig) -> list[dict]:
    """Windows/s of forward + backward + AdamW for each configuration, at its own batch size."""
    rows = []
    for name, path in cfg.train_configs.items():
        policy_cfg = _policy_config(Path(path), cfg)
        policy = ContactGuardWMPolicy(policy_cfg).train()
        optimizer = policy_cfg.get_optimizer_preset().build(policy.parameters())
        batch_size, frames = min(policy_cfg.batch_size, cfg.max_batch_size), policy_cfg.n_frames
        batch = {
            key: torch.rand(batch_size, frames, 3, cfg.camera_size, cfg.camera_size)
            for key in policy.camera_keys
        }
        batch["action"] = torch.randn(batch_size, policy_cfg.n_targets, cfg.action_dim)

        def step(policy=policy, optimizer=optimizer, batch=batch) -> None:
            loss, _ = policy(batch)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()

        step_ms = _timed(step, cfg.train_steps)
        windows = batch_size * policy_cfg.n_targets
        rows.append(
            {
                "benchmark": "train",
                "config": name,
                "batch_size": batch_size,
                "image_size": policy_cfg.image_size,
                "step_ms": round(step_ms, 1),
                "windows_per_s": _sig(1e3 * windows / step_ms),
                "frames_per_s": _sig(1e3 * batch_size * frames * cfg.cameras / step_ms),
            }
        )
    return rows


def _eager_rollout(
    policy: ContactGuardWMPolicy, context: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """The plain loop: embed one action, modulate, predict, slide; K times (B, K, D)."""
    window, latents = context, []
    for k in range(actions.shape[1]):
        z_next = policy.predict_next(window, actions[:, k])  # (B, D)
        latents.append(z_next)
        window = torch.cat([window[:, 1:], z_next[:, None]], dim=1)
    return torch.stack(latents, dim=1)


def _rollout_policy(cfg: BenchConfig) -> ContactGuardWMPolicy:
    """The rollout config's world model in eval mode, with trained-like AdaLN weights (AdaLN-zero starts
    every block as the identity, which would time a model that ignores its actions)."""
    policy = ContactGuardWMPolicy(_policy_config(Path(cfg.rollout_config), cfg)).eval()
    gen = torch.Generator().manual_seed(cfg.seed)
    with torch.no_grad():
        for block in policy.predictor.blocks:
            block.ada[1].weight.normal_(0.0, 0.02, generator=gen)
    return policy


ROLLOUT_MODES = ("eager", "rollout", "rollout_bf16", "compiled")


def _rollout_fns(policy: ContactGuardWMPolicy, modes: list[str]) -> dict[str, tuple[Callable, str]]:
    """mode -> (rollout(context, actions), the path that runs it) for the rollout rows."""
    fns: dict[str, tuple[Callable, str]] = {}
    for mode in modes:
        if mode == "eager":
            fns[mode] = (lambda z, a: _eager_rollout(policy, z, a), "eager")
        else:
            path = {"rollout": "fp32", "rollout_bf16": "bf16", "compiled": "compiled"}[mode]
            fns[mode] = make_rollout(policy, path)
    return fns


def bench_rollout(cfg: BenchConfig) -> list[dict]:
    """Latency of encode (the newest frame's V views at rollout_image_size), rollout (K steps), both; B = 1;
    then one row per encode path."""
    policy = _rollout_policy(cfg)
    gen = torch.Generator().manual_seed(cfg.seed)
    size, c = cfg.rollout_image_size, policy.config.n_context
    obs = {key: torch.rand(1, 3, size, size, generator=gen) for key in policy.camera_keys}  # newest frame
    images = policy.stack_views(obs)  # (1, 1, V, 3, H, W)
    encode_repeats = max(3, cfg.repeats // 4)
    with torch.inference_mode():
        z_ref = policy.encode(images)
        encoders = {path: make_encoder(policy, path) for path in dict.fromkeys(["fp32", *cfg.encode_paths])}
        encode_ms = {
            path: _timed_cpu(lambda f=fn: f(images), encode_repeats) for path, (fn, _) in encoders.items()
        }
        encode_flops = _flops(lambda: policy.encode(images))
        # the guard caches the older C-1 latents: only the newest frame is encoded per check
        context = z_ref.expand(1, c, -1).contiguous()  # (1, C, D)
        fns = _rollout_fns(policy, cfg.rollout_modes)
        rows, eager_ms = [], {}
        actions = {k: torch.randn(1, k, cfg.action_dim, generator=gen) for k in cfg.horizons}
        for mode, (roll, used) in fns.items():
            grad_mode = torch.no_grad if mode == "eager" else torch.inference_mode
            for horizon in cfg.horizons:
                a = actions[horizon]
                with grad_mode():
                    ms, cpu_ms = _timed_cpu(lambda a=a, r=roll: r(context, a), cfg.repeats)
                    ref = policy.rollout(context, a)[0]
                    err = _rel_error(roll(context, a)[0], ref)
                    flops = _flops(lambda a=a: policy.rollout(context, a))
                eager_ms.setdefault(horizon, ms if mode == "eager" else None)
                itemsize = 2 if used == "bf16" else 4
                moved = _weight_bytes_per_step(policy, itemsize) * horizon
                encode_path = "bf16" if mode == "rollout_bf16" else "fp32"
                enc = encode_ms.get(encode_path, encode_ms["fp32"])[0]
                rows.append(
                    {
                        "benchmark": "rollout",
                        "mode": mode,
                        "path": used,
                        "dtype": "bfloat16" if used == "bf16" else "float32",
                        "exact": mode in ("eager", "rollout"),
                        "K": horizon,
                        "encode_ms": round(enc, 3),
                        "rollout_ms": round(ms, 3),
                        "cpu_ms": round(cpu_ms, 3),
                        "total_ms": round(enc + ms, 3),
                        "x_vs_eager": _sig(eager_ms[horizon] / ms) if eager_ms.get(horizon) else "",
                        "weight_GB_s": _sig(moved / ms / 1e6),
                        "GFLOP_s": _sig(flops / ms / 1e6),
                        "max_rel_err": _sig(err),
                    }
                )
        base_ms = encode_ms["fp32"][0]
        for path in cfg.encode_paths:
            fn, used = encoders[path]
            ms, cpu_ms = encode_ms[path]
            rows.append(
                {
                    "benchmark": "encode",
                    "path": used,
                    "views": len(policy.camera_keys),
                    "image_size": size,
                    "encode_ms": round(ms, 3),
                    "cpu_ms": round(cpu_ms, 3),
                    "x_vs_fp32": _sig(base_ms / ms),
                    "GFLOP": _sig(encode_flops / 1e9),
                    "GFLOP_s": _sig(encode_flops / ms / 1e6),
                    "max_rel_err": _sig(_rel_error(fn(images)[0], z_ref[0])),
                }
            )
    return rows


def bench_guard(cfg: BenchConfig) -> list[dict]:
    """ContactGuard latency (``guard.measure_latency``): per-tick ``observe`` (encode the newest frame of
    every view) and per-decision ``check`` (normalise, roll out K, probe) on a chunk closing within k_pre;
    then a loop paced at ``guard_hz`` (observe + check every tick) and the fraction of ticks within a period.
    One row per (encode_path, rollout_path) in ``guard_paths``."""
    from lerobot_contactguard.guard import ContactGuard, measure_latency
    from lerobot_contactguard.probe import FailureProbe
    from lerobot_contactguard.robots.trigger import GripperTrigger

    policy = _rollout_policy(cfg)
    gen = torch.Generator().manual_seed(cfg.seed)
    dim, horizon = policy.config.latent_dim, cfg.guard_horizon
    metadata = {
        "world_model_fingerprint": policy.fingerprint(),
        "k_pre": cfg.guard_k_pre,
        "horizon": horizon,
    }
    features = torch.randn(64, dim, generator=gen, dtype=torch.float64).numpy()
    labels = (torch.arange(64) % 2).numpy()
    probe = FailureProbe(metadata=metadata).fit(features, labels)
    if list(policy.config.action_feature_names) == list(JOINT_NAMES):
        trigger = GripperTrigger.from_preset("aloha_sim", policy.config.action_feature_names)
        grippers, open_value, closed_value = GRIPPER_ACTION_INDICES, GRIPPER_OPEN, GRIPPER_CLOSED
    else:
        trigger = GripperTrigger.from_preset("custom", grippers=(0,), close_threshold=0.5)
        grippers, open_value, closed_value = (0,), 1.0, 0.0
    size = cfg.rollout_image_size
    observation = {key: torch.rand(3, size, size, generator=gen) for key in policy.camera_keys}
    chunk = 0.1 * torch.randn(horizon, cfg.action_dim, generator=gen)
    closure = min(cfg.guard_k_pre, horizon - 1) // 2
    chunk[:, list(grippers)] = open_value
    chunk[closure:, list(grippers)] = closed_value
    rows, reference = [], None
    for encode_path, rollout_path in cfg.guard_paths:
        guard = ContactGuard(
            policy,
            probe,
            trigger,
            k_pre=cfg.guard_k_pre,
            horizon=horizon,
            fps=DEFAULT_FPS,
            encode_path=encode_path,
            rollout_path=rollout_path,
        )
        result = measure_latency(guard, observation, chunk, repeats=cfg.repeats, warmup=1)
        ticks = _paced_ticks(guard, observation, chunk, cfg.guard_hz, cfg.guard_ticks)
        guard.reset()
        guard.observe(observation)
        p_fail = guard.check(chunk).p_fail
        reference = p_fail if reference is None else reference
        encode, decide = result["encode_ms_median"], result["decision_ms_median"]
        period = 1e3 / cfg.guard_hz
        rows.append(
            {
                "benchmark": "guard",
                "encode_path": guard.active_paths["encode"],
                "rollout_path": guard.active_paths["rollout"],
                "views": len(policy.camera_keys),
                "image_size": size,
                "C": policy.config.n_context,
                "K": horizon,
                "encode_ms": round(encode, 3),
                "decision_ms": round(decide, 3),
                "total_ms": round(encode + decide, 3),
                "decision_ms_max": round(result["decision_ms_max"], 3),
                "hz": cfg.guard_hz,
                "tick_ms_median": round(float(np.median(ticks)), 3),
                "ticks_in_period": round(float(np.mean(np.asarray(ticks) <= period)), 3),
                "p_fail_change": float(f"{abs(p_fail - reference):.3g}"),
            }
        )
    return rows


def _paced_ticks(guard, observation: dict, chunk: torch.Tensor, hz: float, ticks: int) -> list[float]:
    """Milliseconds of observe + check per tick, ticks started every 1/hz s (a late tick starts at once)."""
    guard.reset()
    period, spent = 1.0 / hz, []
    next_start = time.perf_counter()
    for _ in range(ticks):
        pause = next_start - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
        start = time.perf_counter()
        guard.observe(observation)
        guard.check(chunk)
        spent.append(1e3 * (time.perf_counter() - start))
        next_start = max(start + period, time.perf_counter())
    guard.reset()
    return spent


def bench_agreement(cfg: BenchConfig) -> list[dict]:
    """P(fail) and verdict changes of each approximate path on a trained guard's test attempts
    (``path_check.path_agreement``); nothing without ``agreement_guard`` and ``agreement_data``."""
    if cfg.agreement_guard is None or cfg.agreement_data is None:
        logger.info("agreement: skipped (pass --agreement_guard and --agreement_data)")
        return []
    from lerobot_contactguard.path_check import path_agreement

    rows = path_agreement(
        cfg.agreement_guard, cfg.agreement_data, cfg.agreement_paths, max_attempts=cfg.agreement_max_attempts
    )
    return [{k: float(f"{v:.4g}") if isinstance(v, float) else v for k, v in row.items()} for row in rows]


def bench_sim(cfg: BenchConfig) -> list[dict]:
    """Simulator generation throughput (``sim.benchmark``), frames/s end to end (start-up, simulation,
    rendering and dataset writing)."""
    from lerobot_contactguard.sim.benchmark import measure_generation_throughput

    result = measure_generation_throughput(
        n_episodes=cfg.sim_episodes, workers=cfg.sim_workers, image_size=cfg.sim_image_size, seed=cfg.seed
    )
    return [{"benchmark": "sim", **result}]


def bench_threshold(cfg: BenchConfig) -> list[dict]:
    """How well each tau rule recovers the best threshold from a small validation split: Youden's J on the
    split itself (``point``, the paper's) against the median of its taus on resamples (``bagged``,
    ``ProbeConfig.tau_resamples``). Scores are synthetic binormal logits, success ~ N(0, 1) and failure
    ~ N(d, 1), so each chosen tau has a known population recall and false-abort rate: ``mean_J`` is the
    population TPR - FPR at the chosen tau averaged over the drawn splits, ``optimal_J`` that of the best tau
    (logit d / 2), ``sd_logit_tau`` and ``sd_far`` the split-to-split spread of tau and of its false-abort rate."""
    rng = np.random.default_rng(cfg.seed)
    rules = {"point": 0, "bagged": cfg.threshold_resamples}
    rows = []
    for d in cfg.threshold_separations:
        for n in cfg.threshold_val_sizes:
            failures = round(n * cfg.threshold_failure_fraction)
            y = np.r_[np.zeros(n - failures), np.ones(failures)].astype(int)  # (n,)
            logits = [rng.normal(d * y, 1.0) for _ in range(cfg.threshold_draws)]  # draws x (n,)
            for rule, resamples in rules.items():
                taus = np.array(
                    [select_threshold(y, expit(z), "youden", resamples=resamples) for z in logits]
                )
                t = logit(taus)
                far, tpr = norm.sf(t), norm.sf(t - d)  # population rates at each chosen tau
                rows.append(
                    {
                        "benchmark": "threshold",
                        "separation_d": d,
                        "val_attempts": n,
                        "val_failures": failures,
                        "rule": rule if not resamples else f"{rule} ({resamples})",
                        "draws": cfg.threshold_draws,
                        "optimal_J": _sig(2 * norm.cdf(d / 2) - 1),
                        "mean_J": _sig(float(np.mean(tpr - far))),
                        "sd_logit_tau": _sig(float(np.std(t))),
                        "sd_far": _sig(float(np.std(far))),
                    }
                )
    return rows


def bench_forecaster(cfg: BenchConfig) -> list[dict]:
    """The forecaster forms of each of ``forecaster_runs`` judged on its training and validation attempts
    (``forecaster_study.study_forecasters``, no timing); nothing without runs."""
    if not cfg.forecaster_runs:
        logger.info("forecaster: skipped (pass --forecaster_runs='[outputs/demo,...]')")
        return []
    from lerobot_contactguard.evaluation.cross_validation import CVConfig
    from lerobot_contactguard.evaluation.forecaster_study import study_forecasters

    rows = []
    for run in cfg.forecaster_runs:
        rows_of_run = study_forecasters(
            run,
            cfg.forecaster_gamma_scales,
            cfg.forecaster_landmarks,
            CVConfig(),
            cfg.forecaster_world_model_episodes,
            cfg.forecaster_segments,
            cfg.forecaster_distilled,
        )
        for row in rows_of_run:
            attempts = row.pop("attempts")
            row = {k: _sig(v, 4) if isinstance(v, float) else v for k, v in row.items()}
            rows.append({"benchmark": "forecaster", "run": str(run), **row, **attempts})
    return rows


BENCHMARKS: list[Callable[[BenchConfig], list[dict]]] = [
    bench_training,
    bench_rollout,
    bench_guard,
    bench_sim,
    bench_agreement,
    bench_threshold,
    bench_forecaster,
]
BENCHMARK_NAMES = [bench.__name__.removeprefix("bench_") for bench in BENCHMARKS]
BENCHMARK_NAMES[0] = "train"  # bench_training


def run_benchmarks(cfg: BenchConfig) -> dict:
    """Runs the selected benchmarks (``cfg.only``, default all) under ``cfg.threads`` and ``cfg.seed``.

    Returns ``{"machine": platform, processor, threads, load averages before / after (1, 5, 15 min),
    "benchmarks": the functions run, "torch": version, "rows": every benchmark's rows}``.
    """
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    load_before = list(os.getloadavg())
    selected = [
        bench
        for bench, name in zip(BENCHMARKS, BENCHMARK_NAMES, strict=True)
        if cfg.only is None or name in cfg.only
    ]
    rows = []
    for bench in tqdm(selected, desc="benchmarks"):
        logger.info("running %s", bench.__name__)
        rows += bench(cfg)
    return {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "threads": torch.get_num_threads(),
            "load_average_before": load_before,  # 1, 5, 15 min: other jobs share these cores
            "load_average_after": list(os.getloadavg()),
        },
        "benchmarks": [bench.__name__ for bench in selected],
        "torch": torch.__version__,
        "rows": rows,
    }
