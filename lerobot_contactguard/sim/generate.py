"""Write the simulated grasp benchmark as LeRobot v3 datasets, with several worker processes.

Output layout under ``output_dir``: one LeRobot dataset per split (``world_model``, ``probe_train``,
``probe_val``, ``probe_test``), each with ``meta/contactguard_attempts.jsonl`` (one row per grasp attempt)
and ``meta/contactguard_split.json`` (the generation manifest: config, progress, completion).
Episode ``i`` of split ``s`` is simulated from a seed derived from (seed, s, i) alone, so a dataset is
the same whatever the number of workers, and an interrupted run resumes exactly where it stopped.
``contactguard_sim.json`` at the top of ``output_dir`` lists what contactguard-sim wrote there (its split
folders, ``report/``): ``overwrite`` removes only those, and ``resume`` regenerates a listed split that a hard
kill left without its manifest. Ctrl-C and SIGTERM are held back while an episode, a split's creation or its
finalisation is being written, so an interrupt at any moment leaves a resumable output.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import shutil
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.sim.constants import ATTEMPTS_FILE, BENCHMARK_REVISION, MANIFEST_FILE, SPLITS
from lerobot_contactguard.sim.episode import EpisodeRecord, EpisodeRunner
from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.output import RUN_MANIFEST, owned_entries, record_entry
from lerobot_contactguard.sim.perturbations import PerturbationDistribution
from lerobot_contactguard.sim.scene import SceneConfig
from lerobot_contactguard.sim.scripted_policy import ScriptedPickConfig

logger = logging.getLogger(__name__)

ROBOT_TYPE = "contactguard_aloha_sim"
REPEATABLE_ENCODER_OPTIONS = {
    "h264": {"x264-params": "mbtree=0"},
    "hevc": {"x265-params": "cutree=0"},
    "libsvtav1": {},
}
"""Codec options under which a seed's video repeats run to run. With x264's macroblock-tree rate control on (its
default), the same rendered frames encoded twice decoded differently at a few frames of some episodes, so two runs
of one seed trained different world models (docs/results.md, "Run to run"); x265's cutree is the same mechanism."""
VIDEO_CODECS = tuple(REPEATABLE_ENCODER_OPTIONS)  # what lerobot's RGBEncoderConfig encodes in software

TASK_TEXT = {"transfer_cube": "Pick up the red cube with the right arm and hold it."}


class GenerationInterrupted(RuntimeError):
    """Raised after a clean stop: finished episodes are saved, ``resume=true`` continues."""


class EncoderFailed(RuntimeError):
    """Raised when lerobot's streaming video encoder lost an episode's video or statistics: the split is left
    unfinished (no manifest), and ``resume=true`` regenerates it from its seeds."""


ENCODER_LOGGER = "lerobot.datasets.video_utils"
"""The logger of lerobot's streaming encoder. It waits 120 s for each camera's encoder thread at the end of an
episode, or 5 s for the thread's result; past either it logs an error and saves the episode without that camera's
statistics, its video possibly cut short (a dataset that later fails to finalise: "Column ... stats/... expected
length 10 but got length 9")."""


class _ErrorRecords(logging.Handler):
    """Collects the messages a logger emits at ERROR and above while attached."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


@contextmanager
def _encoder_errors() -> Iterator[list[str]]:
    """The error messages lerobot's streaming encoder logs inside the block."""
    handler, encoder_logger = _ErrorRecords(), logging.getLogger(ENCODER_LOGGER)
    encoder_logger.addHandler(handler)
    try:
        yield handler.messages
    finally:
        encoder_logger.removeHandler(handler)


@dataclass
class GenerationConfig:
    """What ``contactguard-sim`` writes.

    Attributes:
        output_dir: root folder of all splits; must not exist unless ``resume`` or ``overwrite``.
        repo_prefix: LeRobot repo id prefix; split datasets are ``<repo_prefix>_<split>``.
        world_model_episodes: episodes in the unlabelled world-model split (mixed outcomes). Default 360 (120
            until 2026-12-20: the forecaster, fit on every non-test episode's windows, read the grasp better
            with each 40 more, ``contactguard-bench --forecaster_world_model_episodes``).
        probe_train_episodes: labelled probe training episodes (one attempt each). Default 160 (60 until
            2026-12-18: a probe of 192 dimensions on 60 attempts read the test split 0.04-0.05 AUC lower).
        probe_val_episodes: labelled probe validation episodes. Default 40.
        probe_test_episodes: labelled probe test episodes. Default 60.
        seed: base seed; every episode seed derives from (seed, split, episode index). Default 0.
        workers: simulation processes (1 = simulate in this process). Default 2.
        video: store cameras as MP4 video, as lerobot-record does, encoded as the frames arrive (lerobot's
            streaming encoder); ``false`` stores PNG images in the parquet files. Default True (False until
            2026-12-24: lerobot-train loads a batch of this benchmark's frames from video in about a fifth of
            the time, docs/results.md, "A video benchmark and an 800-step first stage").
        video_codec: the codec of ``video``: one of ``VIDEO_CODECS``; ``libsvtav1`` is lerobot-record's
            default. Each is run with ``REPEATABLE_ENCODER_OPTIONS``, so a seed's video repeats run to run.
            Default ``h264``.
        video_crf: the constant-rate factor of ``video`` (lower is closer to the rendered frames). Default 18.
        overwrite: delete an existing ``output_dir`` first. Default False.
        resume: continue an interrupted run in ``output_dir`` with the same config. Default False.
        n_action_steps: frames executed from each planned chunk before the next is planned. Default 25.
        scene, policy, outcome, perturbations: simulation, scripted policy, labelling and sampling configs.
    """

    output_dir: Path = Path("outputs/contactguard_sim")
    repo_prefix: str = "local/contactguard_sim"
    world_model_episodes: int = 360
    probe_train_episodes: int = 160
    probe_val_episodes: int = 40
    probe_test_episodes: int = 60
    seed: int = 0
    workers: int = 2
    video: bool = True
    video_codec: str = "h264"
    video_crf: int = 18
    overwrite: bool = False
    resume: bool = False
    n_action_steps: int = 25
    scene: SceneConfig = field(default_factory=SceneConfig)
    policy: ScriptedPickConfig = field(default_factory=ScriptedPickConfig)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)
    perturbations: PerturbationDistribution = field(default_factory=PerturbationDistribution)

    def __post_init__(self) -> None:
        self.output_dir = Path(self.output_dir)
        for split, n in self.episodes_per_split().items():
            if n < 0:
                raise ValueError(f"{split}_episodes={n} must be >= 0.")
        if self.video_codec not in VIDEO_CODECS:
            raise ValueError(f"video_codec={self.video_codec!r} is not one of {VIDEO_CODECS}.")
        if not 0 <= self.video_crf <= 51:
            raise ValueError(f"video_crf={self.video_crf} is out of range; expected 0..51.")
        if not 1 <= self.workers <= 64:
            raise ValueError(f"workers={self.workers} is out of range; expected 1..64.")
        if self.overwrite and self.resume:
            raise ValueError("overwrite=true and resume=true contradict each other; choose one.")
        if not 1 <= self.n_action_steps <= self.policy.chunk_size:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} must be in 1..policy.chunk_size ({self.policy.chunk_size})."
            )

    def episodes_per_split(self) -> dict[str, int]:
        """Split name -> number of episodes."""
        return {split: getattr(self, f"{split}_episodes") for split in SPLITS}

    def content_key(self) -> dict:
        """The settings that decide a dataset's content (compared on resume)."""
        keys = ("seed", "video", "n_action_steps", "scene", "policy", "outcome", "perturbations")
        keys += ("video_codec", "video_crf") if self.video else ()
        content = {"revision": BENCHMARK_REVISION, **{k: asdict(self)[k] for k in keys}}
        return json.loads(json.dumps(content, default=list))


def episode_seed(seed: int, split: str, index: int) -> int:
    """Seed (uint32) of episode ``index`` of ``split``; distinct splits draw from distinct streams."""
    return int(np.random.SeedSequence([seed, SPLITS.index(split), index]).generate_state(1)[0])


def dataset_features(scene: SceneConfig, video: bool) -> dict[str, dict]:
    """LeRobot feature spec of the benchmark (shared with the sim Robot's datasets)."""
    image = {
        "dtype": "video" if video else "image",
        "shape": (scene.image_height, scene.image_width, 3),
        "names": ["height", "width", "channels"],
    }
    vector = {"dtype": "float32", "shape": (len(JOINT_NAMES),), "names": list(JOINT_NAMES)}
    return {
        **{f"observation.images.{cam}": dict(image) for cam in scene.cameras},
        "observation.state": dict(vector),
        "action": dict(vector),
        "episode_success": {"dtype": "int64", "shape": (1,), "names": None},
    }


def attempt_row(episode_index: int, record: EpisodeRecord) -> dict:
    """One ``contactguard_attempts.jsonl`` row (this benchmark has one attempt per episode)."""
    return {
        "episode_index": episode_index,
        "attempt_index": 0,
        "closure_frame": record.closure_frame,
        "label": record.outcome.label,
        "failure_kind": record.outcome.failure_kind,
        "perturbation": record.perturbation.to_dict(),
        "perturbation_mode": record.mode,
        "seed": record.seed,
        "cube_position": [round(float(v), 5) for v in record.cube_position],
        "max_lift_m": round(record.outcome.max_lift, 5),
        "push_distance_m": round(record.outcome.push_distance, 5),
    }


_RUNNER: EpisodeRunner | None = None


def _init_worker(cfg: GenerationConfig) -> None:
    global _RUNNER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    _RUNNER = EpisodeRunner(cfg.scene, cfg.policy, cfg.outcome, cfg.n_action_steps)


def _simulate(args: tuple[int, PerturbationDistribution]) -> EpisodeRecord:
    seed, distribution = args
    return _RUNNER.run(seed, distribution=distribution)


class _Simulator:
    """Simulated episodes in seed order, from one process pool shared by all splits (started lazily,
    since each worker pays the import of MuJoCo and lerobot once) or in this process for one worker."""

    def __init__(self, cfg: GenerationConfig):
        self.cfg = cfg
        self._pool = None
        self._runner: EpisodeRunner | None = None

    def records(self, seeds: list[int]) -> Iterator[EpisodeRecord]:
        cfg = self.cfg
        if cfg.workers == 1:
            if self._runner is None:
                self._runner = EpisodeRunner(cfg.scene, cfg.policy, cfg.outcome, cfg.n_action_steps)
            return (self._runner.run(s, distribution=cfg.perturbations) for s in seeds)
        if self._pool is None:
            self._pool = mp.get_context("spawn").Pool(cfg.workers, initializer=_init_worker, initargs=(cfg,))
        return self._pool.imap(_simulate, [(s, cfg.perturbations) for s in seeds])

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()


class SplitWriter:
    """One split's LeRobot dataset plus its attempts file and manifest, resumable."""

    def __init__(self, cfg: GenerationConfig, split: str):
        self.cfg, self.split = cfg, split
        self.root = cfg.output_dir / split
        self.n_episodes = cfg.episodes_per_split()[split]
        self.rows: list[dict] = []
        self.dataset = None

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST_FILE

    def read_manifest(self) -> dict | None:
        return json.loads(self.manifest_path.read_text()) if self.manifest_path.is_file() else None

    def open(self) -> int:
        """Create or resume the dataset; returns how many episodes are already done."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        repo_id = f"{self.cfg.repo_prefix}_{self.split}"
        manifest = self.read_manifest()
        if manifest is not None and manifest["content"] == self.cfg.content_key():
            problem = self._inconsistency(manifest)
            if problem or manifest["episodes_done"] == 0:  # nothing to keep: start the split afresh
                self._discard(problem or "no episode was finished")
                manifest = None
        if manifest is None:
            if self.root.exists():
                if self.split not in owned_entries(self.cfg.output_dir):
                    raise FileExistsError(
                        f"{self.root} exists but has no {MANIFEST_FILE}: a run was killed without a clean "
                        f"stop. Delete {self.root} to regenerate this split (finished splits are kept)."
                    )
                self._discard(f"it has no {MANIFEST_FILE} (a run was killed without a clean stop)")
            record_entry(self.cfg.output_dir, self.split)
            self.dataset = LeRobotDataset.create(
                repo_id,
                fps=self.cfg.scene.fps,
                features=dataset_features(self.cfg.scene, self.cfg.video),
                root=self.root,
                robot_type=ROBOT_TYPE,
                use_videos=self.cfg.video,
                image_writer_threads=2,
                **self._video_writer(),
            )
            return 0
        if manifest["content"] != self.cfg.content_key():
            revision = manifest["content"].get("revision", 1)
            if revision != BENCHMARK_REVISION:
                why = f"benchmark revision {revision}, this is revision {BENCHMARK_REVISION}. Use"
            else:
                why = "a different config. Use the same flags,"
            raise ValueError(
                f"Cannot resume {self.root}: it was generated with {why} a new output_dir, or overwrite=true."
            )
        self.rows = self._read_rows()
        done = manifest["episodes_done"]
        if done < self.n_episodes:
            self.dataset = LeRobotDataset.resume(
                repo_id, root=self.root, image_writer_threads=2, **self._video_writer()
            )
            self.manifest_path.unlink()  # in progress again: a hard kill now leaves no stale manifest
        return done

    def _video_writer(self) -> dict:
        """LeRobotDataset.create / resume arguments of the configured video encoder (none for images)."""
        if not self.cfg.video:
            return {}
        import av
        from lerobot.configs.video import RGBEncoderConfig

        # lerobot's encoder threads hand FFmpeg back its default log callback, which prints every episode's
        # encoder banner (libx264 at INFO level) to stderr; warnings and errors still print
        av.logging.set_libav_level(av.logging.WARNING)
        encoder = RGBEncoderConfig(
            vcodec=self.cfg.video_codec,
            crf=self.cfg.video_crf,
            extra_options=REPEATABLE_ENCODER_OPTIONS[self.cfg.video_codec],
        )
        # a recorder drops a frame its encoder cannot take within 0.1 s (lerobot's queue holds 30); this writer
        # hands over one finished episode at a time, so an unbounded queue (0) holds at most one episode and
        # loses no frame
        return {"rgb_encoder": encoder, "streaming_encoding": True, "encoder_queue_maxsize": 0}

    def _read_rows(self) -> list[dict]:
        path = self.root / ATTEMPTS_FILE
        return [json.loads(line) for line in path.read_text().splitlines()] if path.is_file() else []

    def _inconsistency(self, manifest: dict) -> str | None:
        """Why a split's manifest, attempts file and dataset disagree on the episodes done, or None."""
        done, rows = manifest["episodes_done"], len(self._read_rows())
        info = self.root / "meta" / "info.json"
        saved = json.loads(info.read_text())["total_episodes"] if info.is_file() else 0
        if rows != done or saved != done:
            return f"its manifest says {done} episodes, {ATTEMPTS_FILE} has {rows} and the dataset {saved}"
        return None

    def _discard(self, why: str) -> None:
        """Delete this split's folder (contactguard-sim wrote it) to regenerate it from its seeds."""
        logger.warning("%s: %s; regenerating this split from its seeds", self.root, why)
        shutil.rmtree(self.root)

    def write(self, record: EpisodeRecord) -> None:
        """Append one episode to the dataset and its attempt row to the attempts file."""
        task = TASK_TEXT[self.cfg.scene.task]
        success = np.array([int(record.outcome.success)], dtype=np.int64)
        for t in range(len(record.action)):
            frame = {f"observation.images.{cam}": imgs[t] for cam, imgs in record.images.items()}
            frame.update(
                {"observation.state": record.state[t], "action": record.action[t], "episode_success": success}
            )
            self.dataset.add_frame({**frame, "task": task})
        with _encoder_errors() as errors:
            self.dataset.save_episode()
        if errors:
            raise EncoderFailed(
                f"{self.root}: lerobot's video encoder failed on episode {len(self.rows)} ({'; '.join(errors)}), "
                f"so that episode's video or statistics are incomplete. It waits 120 s for each camera at the "
                f"end of an episode: a run stopped that long (Ctrl-Z, SIGSTOP) or starved of CPU runs past it. "
                f"This split is left unfinished and finished splits are kept: rerun the same command with "
                f"--resume=true to regenerate it from its seeds."
            )
        self.rows.append(attempt_row(len(self.rows), record))
        self._write_attempts()

    def _write_attempts(self) -> None:
        path = self.root / ATTEMPTS_FILE
        tmp = path.with_suffix(".tmp")
        tmp.write_text("".join(json.dumps(row) + "\n" for row in self.rows))
        tmp.replace(path)

    def close(self) -> None:
        """Finalize the dataset (dropping a half-added episode) and record progress in the manifest."""
        if self.dataset is not None:
            if self.dataset.has_pending_frames():
                self.dataset.clear_episode_buffer()
            self.dataset.finalize()
        manifest = {
            "split": self.split,
            "episodes_done": len(self.rows),
            "n_episodes": self.n_episodes,
            "complete": len(self.rows) >= self.n_episodes,
            "seeds": [row["seed"] for row in self.rows],
            "content": self.cfg.content_key(),
        }
        self.manifest_path.parent.mkdir(parents=True, exist_ok=True)
        self.manifest_path.write_text(json.dumps(manifest, indent=1))


def prepare_output(cfg: GenerationConfig) -> None:
    """Refuse to touch an existing output folder unless ``resume`` or ``overwrite`` says so; ``overwrite``
    deletes only what contactguard-sim wrote there and refuses a folder holding nothing of it."""
    out = cfg.output_dir
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"output_dir={out} exists and is not a directory.")
    present = sorted(p.name for p in out.iterdir()) if out.exists() else []
    owned = owned_entries(out) if present else set()
    foreign = [name for name in present if name not in owned]
    if present and (cfg.overwrite or cfg.resume) and not owned:
        raise FileExistsError(
            f"output_dir={out} holds no contactguard-sim output (it has {foreign[:5]}); "
            f"{'overwrite' if cfg.overwrite else 'resume'}=true only touches what contactguard-sim wrote. "
            f"Choose another --output_dir."
        )
    if present and cfg.overwrite:
        if foreign:
            logger.warning("overwrite=true: keeping %s in %s (not written by contactguard-sim)", foreign, out)
        for name in sorted(owned - {RUN_MANIFEST}):
            logger.warning("overwrite=true: deleting %s", out / name)
            shutil.rmtree(out / name)
        (out / RUN_MANIFEST).unlink(missing_ok=True)
    elif present and not cfg.resume:
        raise FileExistsError(
            f"output_dir={out} already exists and is not empty; refusing to overwrite it. Pass "
            f"--resume=true to continue an interrupted run, --overwrite=true to replace it, or choose "
            f"another --output_dir."
        )
    elif not out.exists() and cfg.resume:
        raise FileNotFoundError(f"resume=true but output_dir={out} has nothing to resume.")
    out.mkdir(parents=True, exist_ok=True)
    for name in sorted(owned - {RUN_MANIFEST}) if cfg.resume else []:
        record_entry(out, name)  # an output of an older version: list its entries


class _Interrupts:
    """Ctrl-C / SIGTERM as KeyboardInterrupt, held back inside ``atomic()`` blocks and raised at their end;
    once an interrupt is raised, later ones are ignored while the run finishes writing."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None
        self.stopping = False

    def handler(self, signum, frame) -> None:
        name = signal.Signals(signum).name
        if self.stopping:
            logger.warning("%s ignored: saving what is done, then stopping", name)
        elif self.depth:
            self.pending = signum
        else:
            self.stopping = True
            raise KeyboardInterrupt(name)

    @contextmanager
    def atomic(self):
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
        if not self.depth and self.pending is not None and not self.stopping:
            self.stopping = True
            raise KeyboardInterrupt(signal.Signals(self.pending).name)

    @contextmanager
    def installed(self):
        previous = {sig: signal.signal(sig, self.handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def generate(cfg: GenerationConfig) -> dict[str, Path]:
    """Write every split that has episodes (a split of 0 episodes gets no folder); returns split -> dataset
    root for those. Ctrl-C / SIGTERM stop cleanly at any moment (resumable, also with more episodes per
    split): ``GenerationInterrupted``."""
    seeds = {
        s: [episode_seed(cfg.seed, s, i) for i in range(n)] for s, n in cfg.episodes_per_split().items() if n
    }
    all_seeds = [x for v in seeds.values() for x in v]
    if len(set(all_seeds)) != len(all_seeds):
        raise RuntimeError(f"Episode seed collision for seed={cfg.seed}; choose another seed.")
    with _Interrupts().installed() as interrupts:
        try:
            with interrupts.atomic():
                prepare_output(cfg)
            _generate_splits(cfg, seeds, interrupts)
        except KeyboardInterrupt as err:  # outside a split (a split raises GenerationInterrupted itself)
            raise GenerationInterrupted(
                f"Interrupted ({err}) between splits; every finished episode is saved. Rerun the same "
                f"command with --resume=true to continue."
            ) from err
    return {split: cfg.output_dir / split for split in seeds}


def _generate_splits(cfg: GenerationConfig, seeds: dict[str, list[int]], interrupts: _Interrupts) -> None:
    progress = tqdm(total=sum(map(len, seeds.values())), desc="contactguard-sim", unit="episode")
    simulator = _Simulator(cfg)
    try:
        for split, split_seeds in seeds.items():
            _generate_split(cfg, split, split_seeds, progress, simulator, interrupts)
    finally:
        simulator.close()
        progress.close()


def _generate_split(
    cfg: GenerationConfig,
    split: str,
    seeds: list[int],
    progress: tqdm,
    simulator: _Simulator,
    interrupts: _Interrupts,
) -> None:
    writer = SplitWriter(cfg, split)
    try:
        with interrupts.atomic():
            done = writer.open()
        progress.update(done)
        if done >= len(seeds):
            logger.info("%s: complete (%d episodes), skipped", split, done)
            return
        progress.set_postfix(split=split)
        for record in simulator.records(seeds[done:]):
            with interrupts.atomic():
                writer.write(record)
            progress.update(1)
    except KeyboardInterrupt as err:
        writer.close()  # later interrupts are ignored until the split is finalised
        raise GenerationInterrupted(
            f"Interrupted ({err}) in split {split!r} after {len(writer.rows)}/{len(seeds)} episodes; every "
            f"finished episode is saved. Rerun the same command with --resume=true to continue."
        ) from err
    with interrupts.atomic():
        writer.close()
    logger.info("%s: %d episodes written to %s", split, len(writer.rows), writer.root)
