"""The closed loop on the simulated benchmark: lerobot-eval runs of the scripted policy with and without
the guard.

The scripted pick policy (policy type ``contactguard_scripted``) is saved as a policy directory and composed
with the guard once per abort mode (``contactguard-compose``'s ``compose_guarded``: the same
``contactguard_guarded`` directory a user deploys). Each directory is run by ``lerobot-eval
--env.type=contactguard_aloha`` on the same seeds, so episode i of every run has the same cube pose and
perturbation; the veto handling is the guarded policy's own (``hold``, ``pause_resume``, ``replan`` =
sample the base policy again, ``stop``). ``evaluation/closed_loop.py`` reads the runs and writes the report.

Layout of ``output_dir``: closed_loop.json / .md / .png, timeline_<episode>.png, ``policies/<run>/`` (the
policy directories) and ``runs/<run>/`` (lerobot-eval's eval_info.json and videos, the env's outcomes.jsonl,
the guarded policy's decisions.jsonl, lerobot_eval.log), with <run> = ``unguarded`` or the abort mode.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import NoReturn, TextIO

from tqdm import tqdm

from lerobot_contactguard.evaluation.closed_loop import (
    DECISION_LOG,
    EVAL_INFO,
    OUTCOME_LOG,
    POLICIES_DIR,
    RUNS_DIR,
    UNGUARDED,
    ClosedLoopReport,
    EpisodeResult,
    OperatingTargets,
    check_output_dir,
    closed_loop_timelines,
    commit_outputs,
    latency_stats,
    mode_metrics,
    read_run,
    sigint_deferred,
    write_report,
)
from lerobot_contactguard.evaluation.timeline import write_timelines
from lerobot_contactguard.guard.directory import read_guard_info, resolve_guard_dir
from lerobot_contactguard.guarded.configuration_contactguard_guarded import ABORT_MODES
from lerobot_contactguard.robots.aloha_sim import GRIPPER_OPEN
from lerobot_contactguard.sim.configuration_contactguard_scripted import ContactGuardScriptedConfig
from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.perturbations import PerturbationDistribution
from lerobot_contactguard.sim.scene import SceneConfig
from lerobot_contactguard.sim.scripted_policy import ScriptedPickConfig

logger = logging.getLogger(__name__)


@dataclass
class ClosedLoopConfig:
    """What ``contactguard-closed-loop`` runs.

    Attributes:
        guard_dir: guard directory (contactguard-fit's output) or Hub repo id.
        output_dir: where the report, the policy directories and the runs go: a new or empty folder, or one
            an earlier run wrote (its results are replaced once the new ones are complete). Default
            ``outputs/contactguard_closed_loop``.
        n_episodes: seeded episodes; each runs unguarded once and guarded once per abort mode. Default 20.
        seed: lerobot-eval's ``--seed``: episode i runs with env seed ``seed + i``, from which the env draws
            the episode seed (cube pose, perturbation). Default 0.
        abort_modes: the guarded policy's abort modes to run (distinct values of ``hold``,
            ``pause_resume``, ``replan``, ``stop``). Default ``[pause_resume, hold, replan]``.
        pause_s: ``pause_resume`` pause with the gripper open before the vetoed chunk resumes (s). Default 5.
        hold_steps: ``hold`` ticks held open after a veto before the base policy plans again (>= 1).
            Default 1.
        replan_attempts: ``replan`` re-samples of the base policy per veto (>= 1). Default 3.
        n_action_steps: actions executed from each chunk before the next is planned (1..chunk_size).
            Default 20 (with 50-step chunks a closure k_pre=15 steps ahead always has K=30 steps planned).
        max_episode_s: simulated time after which an episode is stopped (s). Default 20.
        judge_after_s: the grasp is judged this long after the closure and the episode ends (s). Default 2.2.
        device: torch device of the policies. Default ``cpu``.
        num_threads: torch CPU threads of each lerobot-eval process (``OMP_NUM_THREADS``); None: torch's
            default. One thread is several times faster on a busy CPU (README "Speed"). Default 1.
        parallel_runs: lerobot-eval processes run at once (the unguarded run and each abort mode are
            independent runs on the same seeds); 1 runs them one after the other. Their episodes and
            decisions are the same either way. Default 2 (one per core of a 2-core laptop at one thread each).
        timelines_per_kind: timeline pictures of the first abort mode's episodes, at most this many of each
            kind (prevented, missed, false abort, correct pass); 0: none. Default 2.
        targets: the operating point the report reads every tau's trade-off against (``--targets.prevention``,
            ``--targets.false_abort_rate``). Default 0.6 / 0.1.
        scene: the scene (use the image size and action repeat of the guard's training data).
        policy: the scripted policy's timing and geometry.
        outcome: how grasps are judged.
        perturbations: the distribution the scripted policy draws each episode's perturbation from.
    """

    guard_dir: str | None = None
    output_dir: Path = Path("outputs/contactguard_closed_loop")
    n_episodes: int = 20
    seed: int = 0
    abort_modes: list[str] = field(default_factory=lambda: ["pause_resume", "hold", "replan"])
    pause_s: float = 5.0
    hold_steps: int = 1
    replan_attempts: int = 3
    n_action_steps: int = 20
    max_episode_s: float = 20.0
    judge_after_s: float = 2.2
    device: str = "cpu"
    num_threads: int | None = 1
    parallel_runs: int = 2
    timelines_per_kind: int = 2
    targets: OperatingTargets = field(default_factory=OperatingTargets)
    scene: SceneConfig = field(default_factory=SceneConfig)
    policy: ScriptedPickConfig = field(default_factory=ScriptedPickConfig)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)
    perturbations: PerturbationDistribution = field(default_factory=PerturbationDistribution)

    def __post_init__(self) -> None:
        self.output_dir = Path(self.output_dir)
        self.abort_modes = list(self.abort_modes)
        bad = [m for m in self.abort_modes if m not in ABORT_MODES]
        if bad or not self.abort_modes or len(set(self.abort_modes)) != len(self.abort_modes):
            raise ValueError(
                f"abort_modes={self.abort_modes} must be distinct values of {list(ABORT_MODES)}, at least one."
            )
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads={self.num_threads} must be >= 1 or None.")
        if not isinstance(self.timelines_per_kind, int) or self.timelines_per_kind < 0:
            raise ValueError(f"timelines_per_kind={self.timelines_per_kind!r} must be an integer >= 0.")
        for name in ("n_episodes", "hold_steps", "replan_attempts", "parallel_runs"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)!r} must be an integer >= 1.")
        self.scripted_config()  # checks n_action_steps against the planner's chunk size
        if not (math.isfinite(self.pause_s) and self.pause_s >= 0):
            raise ValueError(f"pause_s={self.pause_s} s must be finite and >= 0.")
        for name in ("max_episode_s", "judge_after_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name}={getattr(self, name)} s must be finite and > 0.")

    @property
    def max_frames(self) -> int:
        """Frames after which an episode is stopped (``max_episode_s`` at the scene's fps)."""
        return max(1, round(self.max_episode_s * self.scene.fps))

    def scripted_config(self) -> ContactGuardScriptedConfig:
        """The scripted policy every run uses (alone or as the guarded policy's base)."""
        return ContactGuardScriptedConfig(
            n_action_steps=self.n_action_steps,
            planner=self.policy,
            perturbations=self.perturbations,
            scene=self.scene,
        )


def run_closed_loop(config: ClosedLoopConfig) -> ClosedLoopReport:
    """Runs every episode unguarded and under each abort mode (lerobot-eval), writes the report; returns it.

    Everything is written into a staging folder inside ``output_dir`` and moved into place once complete
    (an earlier run's results are replaced only then). Refuses an ``output_dir`` holding files it did not
    write (FileExistsError). On KeyboardInterrupt the staging folder is removed and the interrupt re-raised.
    """
    if config.guard_dir is None:
        raise ValueError("guard_dir is required: a guard directory (contactguard-fit) or a Hub repo id.")
    check_output_dir(config.output_dir)
    guard = read_guard_info(resolve_guard_dir(config.guard_dir))  # fails early on a bad directory
    _check_guard(guard, config.scene)
    config.output_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".closed_loop.partial-", dir=config.output_dir))
    try:
        report = _run_and_report(config, guard, staging)
        with sigint_deferred():
            commit_outputs(staging, config.output_dir, [t["file"] for t in report.timelines])
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return report


def _run_and_report(config: ClosedLoopConfig, guard: dict, staging: Path) -> ClosedLoopReport:
    policies = _write_policies(config, staging / POLICIES_DIR)
    start = time.perf_counter()
    results: dict[str | None, list[EpisodeResult]] = {}
    runs: dict[str, dict] = {}
    logger.info(
        "running %d episodes with lerobot-eval, unguarded and %s; results go to %s once complete",
        config.n_episodes, ", ".join(config.abort_modes), config.output_dir,
    )  # fmt: skip
    names = {abort_mode: abort_mode or UNGUARDED for abort_mode in [None, *config.abort_modes]}
    jobs = {}  # run name -> (lerobot-eval command, run dir)
    for abort_mode, name in names.items():
        run_dir = staging / RUNS_DIR / name
        jobs[name] = (lerobot_eval_command(config, policies[name], run_dir, abort_mode is not None), run_dir)
    with tqdm(total=config.n_episodes * len(names), desc="contactguard-closed-loop", unit="episode") as bar:
        _run_lerobot_evals(jobs, config.num_threads, config.parallel_runs, bar)
    for abort_mode, name in names.items():
        command, run_dir = jobs[name]
        results[abort_mode] = read_run(run_dir, abort_mode, lambda seed: config.perturbations.draw(seed)[0])
        runs[name] = _run_files(staging, run_dir, policies[name], command, guarded=abort_mode is not None)
    seconds = time.perf_counter() - start
    mode = config.abort_modes[0]
    timelines = closed_loop_timelines(
        staging / RUNS_DIR / mode / DECISION_LOG, results[None], results[mode], config.timelines_per_kind
    )
    paths = write_timelines(timelines, staging, fps=config.scene.fps)
    report = ClosedLoopReport(
        config=json.loads(json.dumps(asdict(config), default=str)),
        guard={**_guard_summary(guard), "dir": str(config.guard_dir)},
        metrics={
            m: mode_metrics(results[None], results[m], guard["tau"], config.targets)
            for m in config.abort_modes
        },
        episodes=[_episode_row(r) for rows in results.values() for r in rows],
        runs=runs,
        seconds=seconds,
        timelines=[
            {"file": path.name, "episode": t.episode, "abort_mode": mode, "label": t.label}
            for t, path in zip(timelines, paths, strict=True)
        ],
    )
    write_report(report, staging)
    return report


def _write_policies(config: ClosedLoopConfig, root: Path) -> dict[str, Path]:
    """The scripted policy's directory and one guarded composition per abort mode: run name -> directory."""
    from lerobot_contactguard.guarded.modeling_contactguard_guarded import compose_guarded
    from lerobot_contactguard.sim.modeling_contactguard_scripted import save_scripted_policy

    dirs = {UNGUARDED: save_scripted_policy(config.scripted_config(), root / UNGUARDED)}
    for mode in config.abort_modes:
        dirs[mode] = root / mode
        compose_guarded(
            dirs[UNGUARDED],
            config.guard_dir,
            dirs[mode],
            abort=mode,
            hold_steps=config.hold_steps,
            pause_s=config.pause_s,
            replan_attempts=config.replan_attempts,
            gripper_open_value=GRIPPER_OPEN,
        )
    return dirs


def lerobot_eval_command(
    config: ClosedLoopConfig, policy_dir: Path, run_dir: Path, guarded: bool
) -> list[str]:
    """The lerobot-eval command line of one run (the env configured as the closed loop's scene; its cameras
    rendered only for a guarded run, since the scripted policy plans from the env's state)."""
    env = [
        "--env.type=contactguard_aloha",
        f"--env.task={config.scene.task}",
        f"--env.fps={config.scene.fps}",
        f"--env.episode_length={config.max_frames}",
        f"--env.judge_after_s={config.judge_after_s}",
        f"--env.outcome_log={run_dir / OUTCOME_LOG}",
        f"--env.render_cameras={str(guarded).lower()}",  # the scripted policy alone does not look
        *dotted_flags("env.scene", config.scene),
        *dotted_flags("env.outcome", config.outcome),
    ]
    log = [f"--policy.decision_log={run_dir / DECISION_LOG}"] if guarded else []
    return [
        "lerobot-eval",
        f"--policy.path={policy_dir}",
        f"--policy.device={config.device}",
        *log,
        *env,
        f"--eval.n_episodes={config.n_episodes}",
        "--eval.batch_size=1",
        f"--seed={config.seed}",
        f"--output_dir={run_dir}",
    ]


def dotted_flags(prefix: str, config: object) -> list[str]:
    """``--prefix.field=value`` for every field of a dataclass (nested ones dotted further)."""
    flags = []
    for f in fields(config):
        value = getattr(config, f.name)
        if is_dataclass(value):
            flags += dotted_flags(f"{prefix}.{f.name}", value)
        elif isinstance(value, list | tuple):
            flags.append(f"--{prefix}.{f.name}=[{','.join(map(str, value))}]")
        elif isinstance(value, bool):
            flags.append(f"--{prefix}.{f.name}={str(value).lower()}")
        else:
            flags.append(f"--{prefix}.{f.name}={value}")
    return flags


def _lines(path: Path) -> int:
    """Lines of a JSON-lines file so far (0 before it exists)."""
    return len(path.read_text().splitlines()) if path.is_file() else 0


EVAL_LOG = "lerobot_eval.log"
"""lerobot-eval's output, in each run's folder."""

PROGRESS_POLL_S = 1.0
"""How often a running lerobot-eval's finished episodes are counted (its outcome log's lines; seconds)."""


def _run_lerobot_evals(
    runs: dict[str, tuple[list[str], Path]], num_threads: int | None, parallel: int, bar: tqdm
) -> None:
    """Runs lerobot-eval (as ``python -m lerobot.scripts.lerobot_eval``) once per ``runs`` entry (name ->
    (command, run dir)), at most ``parallel`` at a time, each one's output in its run dir's lerobot_eval.log;
    ``bar`` counts the finished episodes of all of them (the env's outcome logs) as they finish. A failed run
    stops the others and raises RuntimeError with its log's tail; an interrupt stops them all."""
    env = dict(os.environ)
    if num_threads is not None:
        env["OMP_NUM_THREADS"] = env["MKL_NUM_THREADS"] = str(num_threads)
    waiting, running = list(runs), {}
    show = lambda: bar.update(sum(_lines(d / OUTCOME_LOG) for _, d in runs.values()) - bar.n)  # noqa: E731
    try:
        while waiting or running:
            while waiting and len(running) < parallel:
                name = waiting.pop(0)
                running[name] = _start_lerobot_eval(*runs[name], env)
            bar.set_postfix_str(", ".join(running))
            time.sleep(PROGRESS_POLL_S)
            show()
            for name, (process, log) in list(running.items()):
                if process.poll() is None:
                    continue
                log.close()
                del running[name]
                if process.returncode != 0:
                    _raise_failed(runs[name], process.returncode)
    finally:
        for process, log in running.values():
            process.kill()
            process.wait()
            log.close()
    show()


def _start_lerobot_eval(
    command: list[str], run_dir: Path, env: dict[str, str]
) -> tuple[subprocess.Popen, TextIO]:
    """Starts one lerobot-eval run, its output going to ``run_dir``/lerobot_eval.log: (process, open log)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    log = (run_dir / EVAL_LOG).open("w")
    argv = [sys.executable, "-m", "lerobot.scripts.lerobot_eval", *command[1:]]
    return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env), log


def _raise_failed(run: tuple[list[str], Path], returncode: int) -> NoReturn:
    command, run_dir = run
    log = run_dir / EVAL_LOG
    tail = "\n".join(log.read_text().splitlines()[-15:])
    raise RuntimeError(
        f"lerobot-eval exited with {returncode} ({' '.join(command)}); last lines of {log}:\n{tail}"
    )


def _run_files(staging: Path, run_dir: Path, policy_dir: Path, command: list[str], guarded: bool) -> dict:
    relative = lambda path: str(path.relative_to(staging))  # noqa: E731
    shown = [arg.replace(str(staging) + os.sep, "") for arg in command]
    return {
        "dir": relative(run_dir),
        "policy": relative(policy_dir),
        "eval_info": relative(run_dir / EVAL_INFO),
        "outcomes": relative(run_dir / OUTCOME_LOG),
        "decisions": relative(run_dir / DECISION_LOG) if guarded else None,
        "command": " ".join(shown),
    }


def _check_guard(guard: dict, scene: SceneConfig) -> None:
    """The guard was built for this scene's control rate (cameras and actions: ``compose_guarded`` checks them)."""
    fps = guard["fps"]
    if not math.isclose(fps, scene.fps):
        raise ValueError(
            f"The guard runs at fps={fps}, the scene at {scene.fps} (scene.action_repeat={scene.action_repeat}): "
            "use the scene settings of the guard's training data."
        )


def _guard_summary(guard: dict) -> dict:
    keys = ("tau", "k_pre", "horizon", "fps", "world_model_fingerprint")
    return {key: guard.get(key) for key in keys}


def _episode_row(result: EpisodeResult) -> dict:
    row = asdict(result)
    row["latency_ms"] = latency_stats(row.pop("latencies_ms"))
    return row
