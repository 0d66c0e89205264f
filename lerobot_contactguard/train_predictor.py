"""The world model's second training stage, from datasets on disk to a ``contactguard_wm`` checkpoint.

``run(cfg)`` loads a trained ``contactguard_wm``, encodes every frame of the given unlabelled LeRobot datasets
once with its frozen encoder (cached under ``<output_dir>/latents/``), trains the action embedder and predictor
on open-loop K-step windows (``world_model/latent_training.py``), keeps the step with the lowest held-out error
at step K, optionally fits the forecaster of z_{t+K} on windows anchored before the gripper closures
(``--forecaster.fit=true``, ``world_model/forecaster.py``; the guard then reads it), and writes an ordinary ``contactguard_wm`` directory (config.json, model.safetensors, processors)
that ``load_world_model``, ``contactguard-fit`` and the guard load unchanged. An interrupted run resumes from
``training_state.pt`` with ``resume=true``.

Output layout::

    <output_dir>/config.json, model.safetensors, policy_*processor*.json   the world model (at the end)
    <output_dir>/train_predictor.json   provenance, held-out history, the kept step, per-step errors
    <output_dir>/report.md, open_loop_error.png
    <output_dir>/latents/<i>_<dataset>.safetensors   the frame latents (reused on resume)
    <output_dir>/training_state.pt   what a resumed run starts from
"""

from __future__ import annotations

import dataclasses
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm.auto import tqdm

from lerobot_contactguard.attempts.dataset_files import (
    EpisodeSelection,
    check_episode_selection,
    dataset_episodes,
    episodes_per_root,
    missing_datasets,
    name_episodes,
)
from lerobot_contactguard.attempts.extract import episode_columns
from lerobot_contactguard.attempts.find import check_dataset_actions
from lerobot_contactguard.features import encode_episodes
from lerobot_contactguard.robots.trigger import GripperTrigger, TriggerConfig
from lerobot_contactguard.world_model import load_world_model, save_world_model
from lerobot_contactguard.world_model.forecaster import (
    ForecasterConfig,
    anchor_rows,
    anchored_errors,
    fit_forecaster,
)
from lerobot_contactguard.world_model.latent_training import (
    EpisodeLatents,
    PredictorTrainingConfig,
    TrainingState,
    WindowSampler,
    is_trained,
    open_loop_error,
    split_episodes,
    train_predictor,
)

logger = logging.getLogger(__name__)

SUMMARY_FILE = "train_predictor.json"
STATE_FILE = "training_state.pt"
LATENTS_DIR = "latents"
EVAL_STRIDE = 4  # every 4th window start of the held-out episodes is evaluated
PREDICTOR_SIZES = ("depth", "heads", "head_dim", "ffn_dim", "head_hidden_mult")


def fresh_predictor(world_model, sizes: dict[str, int]):
    """A copy of ``world_model`` with its encoder and statistics, and a new (untrained) action embedder and
    predictor of the given sizes (the rest of the config unchanged)."""
    config = dataclasses.replace(world_model.config, **sizes)
    model = type(world_model)(config, dataset_stats=world_model.normalization_stats())
    kept = {k: v for k, v in world_model.state_dict().items() if not is_trained(k)}
    missing, unexpected = model.load_state_dict(kept, strict=False)
    if unexpected or not all(is_trained(k) for k in missing):
        raise ValueError(
            f"fresh_predictor: the encoder did not carry over (missing {missing}, unexpected {unexpected})."
        )
    return model.to(next(world_model.parameters()).device).eval()


@dataclass
class TrainPredictorConfig:
    """Options of ``contactguard-train-predictor``.

    Attributes:
        world_model: the ``contactguard_wm`` checkpoint to start from (lerobot-train's output directory or its
            ``checkpoints/last/pretrained_model``). Required.
        datasets: unlabelled LeRobot dataset roots to train on (every episode that is not a test episode).
            Required.
        episodes: the episodes to train on (every episode but the test episodes): indices of the one
            ``datasets`` root, or with several roots one entry per root, in their order, each a list of indices
            or null for all of that root (``--episodes='[null,[0,1,2]]'``). None: every episode of each root.
            Default None.
        output_dir: where the trained world model and its records go; must not exist or be empty unless
            ``resume``. Required.
        training: the schedule and objective (``--training.steps=...``).
        forecaster: the forecaster of z_{t+K} (``--forecaster.fit=true`` fits it; ``--forecaster.k_pre``
            must be the guard's k_pre). Default: not fit.
        trigger: the gripper trigger that finds the closures the forecaster's windows are anchored at
            (``--trigger.preset=...``, as for contactguard-fit); used only with ``--forecaster.fit=true``.
            Default the ``piper`` preset.
        predictor: sizes of a fresh predictor (and action embedder) to train instead of continuing the loaded
            one, e.g. ``--predictor='{depth: 2, ffn_dim: 512}'`` (keys: depth, heads, head_dim, ffn_dim,
            head_hidden_mult; the others keep the loaded model's); empty: continue the loaded predictor.
            Default empty.
        resume: continue the interrupted run in ``output_dir`` (same world model, datasets and training).
            Default False.
        encode_batch_size: frames per encoder call. Default 64.
        num_workers: frame-decoding processes while encoding. Default 2.
        num_threads: torch CPU threads; None leaves torch's default. Default None.
        device: torch device. Default ``cpu``.
    """

    world_model: Path | None = None
    datasets: list[Path] = field(default_factory=list)
    episodes: EpisodeSelection = None
    output_dir: Path | None = None
    training: PredictorTrainingConfig = field(default_factory=PredictorTrainingConfig)
    forecaster: ForecasterConfig = field(default_factory=ForecasterConfig)
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    predictor: dict[str, int] = field(default_factory=dict)
    resume: bool = False
    encode_batch_size: int = 64
    num_workers: int = 2
    num_threads: int | None = None
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.world_model is None or self.output_dir is None or not self.datasets:
            raise ValueError("--world_model, --datasets='[ROOT,...]' and --output_dir are required.")
        self.world_model, self.output_dir = Path(self.world_model), Path(self.output_dir)
        self.datasets = [Path(d) for d in self.datasets]
        missing = missing_datasets(self.datasets)
        if missing:
            raise FileNotFoundError(f"--datasets: not a LeRobot dataset (no meta/info.json): {missing}.")
        selection = check_episode_selection(self.datasets, self.episodes, "--episodes", "--datasets")
        n_episodes = sum(len(dataset_episodes(r, e)) for r, e in zip(self.datasets, selection, strict=True))
        if n_episodes < 2:
            raise ValueError(
                f"--datasets {[str(d) for d in self.datasets]} hold {n_episodes} episode(s): the step kept and "
                "the forecaster's ridge strength are chosen on held-out episodes, so this stage needs at least 2."
            )
        unknown = sorted(set(self.predictor) - set(PREDICTOR_SIZES))
        if unknown:
            raise ValueError(
                f"--predictor has unknown keys {unknown}; expected some of {list(PREDICTOR_SIZES)}."
            )
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads={self.num_threads} must be >= 1 or None.")
        used = self.output_dir.is_dir() and any(self.output_dir.iterdir())
        if used and not self.resume:
            raise FileExistsError(
                f"output_dir {self.output_dir} is not empty; choose a new folder, or pass --resume=true to "
                "continue the run that is there."
            )
        if self.resume and not (self.output_dir / STATE_FILE).is_file():
            raise FileNotFoundError(f"--resume=true: {self.output_dir} has no {STATE_FILE} to resume from.")

    def root_episodes(self) -> list[list[int] | None]:
        """Each ``datasets`` root's episodes to train on, in order (None: all of that root)."""
        return episodes_per_root(len(self.datasets), self.episodes, "--episodes", "--datasets")

    def identity(self) -> dict:
        """What a resumed run must share with the one it continues."""
        return {
            "world_model": str(self.world_model),
            "datasets": [str(d) for d in self.datasets],
            "dataset_episodes": self.episodes,  # as given: None, one root's list, or one entry per root
            "training": asdict(self.training),
            "predictor": dict(self.predictor),
            "forecaster": asdict(self.forecaster),
            "trigger": asdict(self.trigger),
        }


def read_latents(cache_file: Path) -> EpisodeLatents:
    """The frame latents a second stage cached in ``cache_file`` (``<output_dir>/latents/<i>_<dataset>``)."""
    tensors = load_file(str(cache_file))
    return EpisodeLatents(tensors["latents"], tensors["actions"], tensors["episode"])


def cached_latents(
    world_model, root: Path, episodes: list[int] | None, cache_file: Path, cfg: TrainPredictorConfig
) -> EpisodeLatents:
    """The frame latents of ``root``'s ``episodes`` (None: all): read from ``cache_file`` if this world model
    wrote it for the same episodes, else encoded."""
    identity = {"fingerprint": world_model.fingerprint(), "episodes": episodes}
    meta = cache_file.with_suffix(".json")
    if cache_file.is_file() and meta.is_file():
        written = json.loads(meta.read_text())
        if {k: written.get(k) for k in identity} == identity:
            logger.info("latents of %s read from %s", root, cache_file)
            return read_latents(cache_file)
    dataset = LeRobotDataset(f"local/{root.name}", root=root, episodes=episodes)
    check_dataset_actions(dataset, world_model.config.action_feature_names or [])
    cache = encode_episodes(world_model, dataset, cfg.encode_batch_size, cfg.num_workers)
    cache_file.parent.mkdir(parents=True, exist_ok=True)
    save_file(asdict(cache), str(cache_file))
    meta.write_text(json.dumps({**identity, "root": str(root)}))
    return cache


def run(cfg: TrainPredictorConfig) -> dict:
    """Train, write the world model and its records into ``cfg.output_dir``; returns the summary dict."""
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    out = cfg.output_dir
    out.mkdir(parents=True, exist_ok=True)
    world_model = load_world_model(cfg.world_model, cfg.device)
    if world_model.config.use_state:
        raise ValueError(
            f"{cfg.world_model} uses state (use_state=true): the second stage caches latents only and cannot "
            "train it; use the lerobot-train checkpoint as it is."
        )
    # the forecaster's trigger, built now so that one that does not fit these actions fails before the training
    trigger = cfg.trigger.build(world_model.config.action_feature_names or []) if cfg.forecaster.fit else None
    source_fingerprint, first_stride = world_model.fingerprint(), world_model.config.frame_stride
    if first_stride != 1:
        logger.info(
            "the first stage's predictor stepped %d frames; this stage trains it at one", first_stride
        )
        world_model.config.frame_stride = 1  # what the predictor is judged and trained as from here on
    caches = [
        cached_latents(world_model, root, episodes, out / LATENTS_DIR / f"{i}_{root.name}.safetensors", cfg)
        for i, (root, episodes) in enumerate(zip(cfg.datasets, cfg.root_episodes(), strict=True))
    ]
    cache = EpisodeLatents.concat(caches)
    t = cfg.training
    train_ids, val_ids = split_episodes(cache.episode_ids(), t.val_fraction, t.seed)
    c = int(world_model.config.n_context)
    train = WindowSampler(cache.select_episodes(train_ids), c, t.horizon)
    held_out = WindowSampler(cache.select_episodes(val_ids), c, t.horizon, stride=EVAL_STRIDE)
    logger.info(
        "%d frames of %d episodes (%d held out); %d training windows, %d held-out windows",
        len(cache),
        len(cache.episode_ids()),
        len(val_ids),
        len(train),
        len(held_out),
    )
    before = open_loop_error(world_model, held_out)  # the loaded (lerobot-train) predictor
    if cfg.predictor:
        world_model = fresh_predictor(world_model, cfg.predictor)
        logger.info("training a fresh predictor of sizes %s", cfg.predictor)
    state = _load_state(out, cfg) if cfg.resume else None
    with tqdm(total=t.steps, initial=state.step if state else 0, desc="train predictor", unit="step") as bar:
        state = train_predictor(
            world_model, train, held_out, t, state, lambda s: _save_state(out, cfg, s), bar
        )
    forecaster = None
    if trigger is not None:
        f = cfg.forecaster
        world_model = with_forecaster(world_model, t.horizon, f.landmarks, f.plan_residual, f.segments)
        forecaster = fit_and_compare(world_model, cfg, trigger, caches, val_ids)
    summary = {
        **cfg.identity(),
        "source_fingerprint": source_fingerprint,
        "first_stage_frame_stride": first_stride,
        "fingerprint": world_model.fingerprint(),
        "frames": len(cache),
        "episodes": len(cache.episode_ids()),
        "held_out_episodes": len(val_ids),
        "training_windows": len(train),
        "held_out_windows": len(held_out),
        "best_step": state.best_step,
        "history": state.history,
        "open_loop_error_before": before,
        "open_loop_error_after": open_loop_error(world_model, held_out),
        "forecaster_fit": forecaster,
    }
    save_world_model(world_model, out)
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    write_report(summary, out)
    return summary


def read_summary(output_dir: Path, needed_by: str) -> dict:
    """The ``train_predictor.json`` of a contactguard-train-predictor output folder; a missing one is an error
    that names ``needed_by`` (the flag or command that needs it)."""
    path = Path(output_dir) / SUMMARY_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{needed_by}: {output_dir} has no {SUMMARY_FILE}; pass the output folder of a finished "
            "contactguard-train-predictor run."
        )
    return json.loads(path.read_text())


def with_forecaster(
    world_model, horizon: int, landmarks: int = 0, plan_residual: bool = False, segments: int = 1
):
    """A copy of ``world_model`` (every weight kept but those of a forecaster it has) that carries an unfitted
    forecaster of z_{t+horizon}: the kernel forecaster on ``landmarks`` windows, or the linear one (0); with
    ``plan_residual``, reading the chunk's residual from the plan the scene predicts too; reading the mean
    action of each of the chunk's ``segments`` parts."""
    config = dataclasses.replace(
        world_model.config,
        forecast_horizon=horizon,
        forecast_landmarks=landmarks,
        forecast_plan_residual=plan_residual,
        forecast_segments=segments,
    )
    model = type(world_model)(config, dataset_stats=world_model.normalization_stats())
    state = {k: v for k, v in world_model.state_dict().items() if not k.startswith("forecaster.")}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if unexpected or not all(k.startswith("forecaster.") for k in missing):
        raise ValueError(
            f"with_forecaster: weights did not carry over (missing {missing}, unexpected {unexpected})."
        )
    return model.to(next(world_model.parameters()).device).eval()


def closure_frames(root: Path, trigger: GripperTrigger) -> dict[int, list[int]]:
    """Episode id -> frames of every armed gripper closure ``trigger`` finds in the dataset at ``root``."""
    columns = episode_columns(LeRobotDataset(f"local/{root.name}", root=root), ["action"])
    return {ep: trigger.closures(col["action"]) for ep, col in columns.items()}


def anchored_windows(
    world_model,
    roots: list[Path],
    caches: list[EpisodeLatents],
    trigger: GripperTrigger,
    f: ForecasterConfig,
    horizon: int,
) -> tuple[EpisodeLatents, Tensor]:
    """The datasets' caches as one, and its rows anchored k_pre +- jitter frames before every closure
    ``trigger`` finds in the dataset at each root (``anchor_rows``): the forecaster's fitting windows."""
    c = int(world_model.config.n_context)
    rows, offset = [], 0
    for root, part in zip(roots, caches, strict=True):
        closures = closure_frames(root, trigger)
        rows.append(anchor_rows(part.episode, closures, f.k_pre, f.jitter, c, horizon) + offset)
        offset += len(part)
    return EpisodeLatents.concat(caches), torch.cat(rows)


def fit_and_compare(
    world_model, cfg: TrainPredictorConfig, trigger: GripperTrigger, caches: list[EpisodeLatents], val_ids
) -> dict:
    """Fit ``world_model.forecaster`` on every dataset's anchored windows; its record, with the K-step MSE of
    forecast, rollout and z_t on the held-out episodes' windows (a forecaster fit without them)."""
    f, horizon = cfg.forecaster, world_model.forecaster.horizon
    cache, rows = anchored_windows(world_model, cfg.datasets, caches, trigger, f, horizon)
    held = torch.isin(cache.episode[rows], val_ids)
    logger.info("forecaster: %d anchored windows (%d in held-out episodes)", len(rows), int(held.sum()))
    record = fit_forecaster(world_model.forecaster, cache, rows, f)
    check = world_model.forecaster.unfitted_copy()
    fit_forecaster(check, cache, rows[~held], dataclasses.replace(f, alphas=[record["alpha"]]))
    record["held_out"] = {
        "windows": int(held.sum()),
        **anchored_errors(world_model, check, cache, rows[held]),
    }
    logger.info("forecaster: alpha %g, held-out MSE at K %s", record["alpha"], record["held_out"])
    return record


def _save_state(out: Path, cfg: TrainPredictorConfig, state: TrainingState) -> None:
    """training_state.pt, written to a temporary name first so that an interrupt never leaves half a file."""
    tmp = out / f"{STATE_FILE}.tmp"
    torch.save({"identity": cfg.identity(), "state": asdict(state)}, tmp)
    tmp.replace(out / STATE_FILE)


def _load_state(out: Path, cfg: TrainPredictorConfig) -> TrainingState:
    saved = torch.load(out / STATE_FILE, weights_only=False)
    saved["identity"] = {"dataset_episodes": None, **saved["identity"]}  # a run before --episodes read all
    if saved["identity"] != cfg.identity():
        raise ValueError(
            f"--resume=true: {out / STATE_FILE} was written by a run with other settings "
            f"({saved['identity']}); this run has {cfg.identity()}. Resume with the same flags or use a new "
            "output_dir."
        )
    return TrainingState(**saved["state"])


def write_report(summary: dict, out: Path) -> None:
    """report.md and open_loop_error.png: the held-out error per step before and after this stage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    before, after = summary["open_loop_error_before"], summary["open_loop_error_after"]
    steps = list(range(1, len(after["rollout"]) + 1))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, before["rollout"], label="rollout before (lerobot-train)")
    ax.plot(steps, after["rollout"], label="rollout after (this stage)")
    ax.plot(steps, after["persistence"], "--", label="nothing changes (z_t)")
    ax.set_xlabel("rollout step k (frames ahead)")
    ax.set_ylabel("held-out MSE to the real z_{t+k}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "open_loop_error.png", dpi=120)
    plt.close(fig)
    k = len(steps)
    shown = sorted({1, 5, 10, 15, 20, 25, k} & set(steps))
    lines = [
        "# Predictor trained on cached latents",
        "",
        f"From `{summary['world_model']}` on {summary['episodes']} episodes ({summary['frames']} frames) of "
        f"{_named_datasets(summary)}; {summary['held_out_episodes']} episodes held out. "
        f"Kept step {summary['best_step']} of {summary['training']['steps']} (lowest held-out MSE at k={k}).",
        "",
        "| k | rollout before | rollout after | nothing changes (z_t) |",
        "|---|---|---|---|",
        *(
            f"| {s} | {before['rollout'][s - 1]:.4f} | {after['rollout'][s - 1]:.4f} | "
            f"{after['persistence'][s - 1]:.4f} |"
            for s in shown
        ),
        "",
        "| step | train loss | held-out MSE at k=K | mean over 1..K |",
        "|---|---|---|---|",
        *(
            f"| {r['step']} | {r['train_loss']:.4f} | {r['val_mse_at_k']:.4f} | {r['val_mse_mean']:.4f} |"
            for r in summary["history"]
        ),
        "",
        "![held-out open-loop error](open_loop_error.png)",
        "",
        *_forecaster_lines(summary["forecaster_fit"], k),
    ]
    (out / "report.md").write_text("\n".join(lines))


def _forecaster_lines(record: dict | None, k: int) -> list[str]:
    """The report's forecaster section (nothing when it was not fit)."""
    if record is None:
        return []
    held, kernel, plan = record["held_out"], record.get("kernel"), record.get("plan")
    form = (
        f"kernel ridge regression, RBF kernel on {kernel['landmarks']} landmark windows (gamma "
        f"{kernel['gamma']:.4g}: {kernel['gamma_scale']:g} over the windows' median squared distance)"
        if kernel
        else "linear ridge regression"
    )
    if plan:
        form += (
            ", reading the chunk summary's distance from the plan that a ridge map of z_t predicts (strength "
            f"{plan['alpha']:g}, held-out R^2 {plan['r2']:.3f})"
        )
    return [
        f"## {'Kernel' if kernel else 'Linear'} forecaster (the guard's z_hat_{{t+K}})",
        "",
        f"A {form}, fit on {record['windows']} windows of {record['episodes']} episodes anchored k_pre +- "
        f"jitter frames before the gripper closures; ridge strength {record['alpha']:g} chosen by "
        f"episode-grouped folds (z_t's MSE at k={k} on the same windows: {record['persistence_mse']:.4f}).",
        "",
        "| ridge strength | held-out-fold MSE at k=K |",
        "|---|---|",
        *(f"| {alpha:g} | {mse:.4f} |" for alpha, mse in record["cv_mse"].items()),
        "",
        f"On the {held['windows']} anchored windows of the held-out episodes (a forecaster fit without them), "
        f"MSE to the real z_{{t+{k}}}:",
        "",
        "| forecast | rollout (this stage's predictor) | nothing changes (z_t) |",
        "|---|---|---|",
        f"| {held['forecast']:.4f} | {held['rollout']:.4f} | {held['persistence']:.4f} |",
        "",
    ]


def _named_datasets(summary: dict) -> str:
    """The report's datasets, each with the episodes read from it: "`a` (all), `b` (episodes [0, 1, 2])"."""
    roots = summary["datasets"]
    selection = episodes_per_root(len(roots), summary.get("dataset_episodes"), "--episodes", "--datasets")
    return ", ".join(
        f"`{root}` ({'all' if chosen is None else f'episodes {name_episodes(sorted(chosen))}'})"
        for root, chosen in zip(roots, selection, strict=True)
    )
