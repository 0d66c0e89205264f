"""contactguard-bench: world-model throughput and rollout latency on this machine.

    contactguard-bench                       # JSON to outputs/bench/world_model.json + a table
    contactguard-bench --train_steps=5 --repeats=50 --threads=2

Rows come from the functions in ``BENCHMARKS`` (each takes the config, returns a list of row dicts);
add a function there to add rows. Training throughput is the model's forward + backward + AdamW step
on synthetic batches (data loading excluded), in windows/s (one window = C context latents -> one
target; a sample holds L of them). Rollout latency: encode the newest frame's views, roll out K steps,
both, with the per-step eager loop (``predict_next`` K times) against ``rollout`` (batched action
embedding and AdaLN modulation for all K, then the loop under ``torch.inference_mode``).
"""

import json
import logging
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import torch
from lerobot.configs.train import TrainPipelineConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from tqdm import tqdm

from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy

logger = logging.getLogger("contactguard-bench")
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"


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
    """

    output: Path = Path("outputs/bench/world_model.json")
    train_configs: dict[str, Path] = field(
        default_factory=lambda: {
            "cpu": CONFIG_DIR / "contactguard_wm_cpu.json",
            "paper": CONFIG_DIR / "contactguard_wm_paper.json",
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

    def __post_init__(self) -> None:
        for name in (
            "train_steps",
            "max_batch_size",
            "cameras",
            "camera_size",
            "action_dim",
            "rollout_image_size",
            "repeats",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1, got {getattr(self, name)}.")
        if not self.horizons or min(self.horizons) < 1:
            raise ValueError(f"`horizons` must be positive rollout lengths, got {self.horizons}.")
        for name, path in self.train_configs.items():
            if not Path(path).is_file():
                raise FileNotFoundError(f"train_configs['{name}']: {path} does not exist.")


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
    policy.batch_size = train.batch_size  # carried for the benchmark only
    return policy


def _timed(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn`` in milliseconds, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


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
                "windows_per_s": round(1e3 * windows / step_ms, 1),
                "frames_per_s": round(1e3 * batch_size * frames * cfg.cameras / step_ms, 1),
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


def bench_rollout(cfg: BenchConfig) -> list[dict]:
    """Latency of encode (the newest frame's V views at rollout_image_size), rollout (K steps), both; B = 1."""
    policy_cfg = _policy_config(Path(cfg.train_configs["paper"]), cfg)
    policy = ContactGuardWMPolicy(policy_cfg).eval()
    gen = torch.Generator().manual_seed(cfg.seed)
    with torch.no_grad():
        for block in policy.predictor.blocks:  # AdaLN-zero starts as identity: time a trained-like block
            block.ada[1].weight.normal_(0.0, 0.02, generator=gen)
    size, c = cfg.rollout_image_size, policy_cfg.n_context
    obs = {key: torch.rand(1, 3, size, size, generator=gen) for key in policy.camera_keys}  # newest frame
    rows = []
    for mode in ("eager", "fast"):
        guard = torch.no_grad if mode == "eager" else torch.inference_mode
        roll = _eager_rollout if mode == "eager" else ContactGuardWMPolicy.rollout
        with guard():
            encode_ms = _timed(lambda: policy.encode_observation(obs), max(3, cfg.repeats // 4))
            # the guard caches the older C-1 latents: only the newest frame is encoded per check
            context = policy.encode_observation(obs)[:, None].expand(1, c, -1)  # (1, C, D)
            for horizon in cfg.horizons:
                actions = torch.randn(1, horizon, cfg.action_dim, generator=gen)
                rollout_ms = _timed(lambda a=actions, c=context, r=roll: r(policy, c, a), cfg.repeats)
                rows.append(
                    {
                        "benchmark": "rollout",
                        "mode": mode,
                        "K": horizon,
                        "encode_ms": round(encode_ms, 2),
                        "rollout_ms": round(rollout_ms, 2),
                        "total_ms": round(encode_ms + rollout_ms, 2),
                    }
                )
    return rows


BENCHMARKS: list[Callable[[BenchConfig], list[dict]]] = [bench_training, bench_rollout]


def format_table(rows: list[dict]) -> str:
    """One aligned text table per benchmark kind."""
    blocks = []
    for kind in dict.fromkeys(row["benchmark"] for row in rows):
        group = [row for row in rows if row["benchmark"] == kind]
        columns = list(dict.fromkeys(key for row in group for key in row))
        cells = [[str(row.get(col, "")) for col in columns] for row in group]
        widths = [max(len(col), *(len(r[i]) for r in cells)) for i, col in enumerate(columns)]
        lines = ["  ".join(col.ljust(w) for col, w in zip(columns, widths, strict=True))]
        lines.append("  ".join("-" * w for w in widths))
        lines += ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in cells]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def run(cfg: BenchConfig) -> dict:
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rows = []
    for bench in tqdm(BENCHMARKS, desc="benchmarks"):
        logger.info("running %s", bench.__name__)
        rows += bench(cfg)
    result = {
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "threads": torch.get_num_threads(),
        },
        "torch": torch.__version__,
        "rows": rows,
    }
    cfg.output.parent.mkdir(parents=True, exist_ok=True)
    cfg.output.write_text(json.dumps(result, indent=2))
    return result


@draccus.wrap()
def _main(cfg: BenchConfig) -> None:
    result = run(cfg)
    print(format_table(result["rows"]))
    logger.info("wrote %s", cfg.output)


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    _main()


if __name__ == "__main__":
    main()
