"""The end-to-end pipeline on the built-in simulated benchmark, as resumable steps.

Each step runs one of the project's (or lerobot's) own command-line tools in a subprocess, exactly as a
user would type it, with its output streamed to the terminal and to ``<output_dir>/logs/<step>.log``. A
step that finished leaves ``<output_dir>/<step>/.done``; a rerun skips it unless asked to redo it.
"""

from __future__ import annotations

import json
import logging
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from lerobot_contactguard.configs import config_path

DONE_MARKER = ".done"
FIT_ON = ("forecast", "future")
"""contactguard-fit's ``--fit_on`` values (``fit.FIT_ON``; not imported: it would double this module's import
time), checked before the first step runs."""
TAU_FROM = ("val", "out_of_fold")
"""contactguard-fit's ``--tau_from`` values (``fit.TAU_FROM``), likewise."""


@dataclass(frozen=True)
class Step:
    """One pipeline step: a name, what does it, and a line for the progress log.

    Attributes:
        name: short step name; also the name of its output folder under the demo's output directory.
        command: builds the argv of a command-line tool from the step's (not yet existing) output folder.
        function: or, for a step that is no command of its own, a function of the output folder.
        description: one line for the progress log.
    """

    name: str
    description: str
    command: Callable[[Path], list[str]] | None = None
    function: Callable[[Path], None] | None = None

    def __post_init__(self) -> None:
        if (self.command is None) == (self.function is None):
            raise ValueError(f"step '{self.name}' needs exactly one of `command` and `function`.")


@dataclass
class StepResult:
    """What running (or skipping) a step gave: its name, whether it ran, and how long it took (s)."""

    name: str
    ran: bool
    seconds: float
    output_dir: Path
    log_file: Path | None = field(default=None)


def console_script(name: str) -> str:
    """Path of a console script installed beside the running interpreter (the venv's bin/)."""
    candidate = Path(sys.executable).parent / name
    if not candidate.is_file():
        raise FileNotFoundError(
            f"console script '{name}' not found next to {sys.executable}; install the package "
            "(`pip install -e '.[sim,dev]'`) in this environment."
        )
    return str(candidate)


def _stream(process: subprocess.Popen, log_file: Path) -> None:
    """Copy the child's combined output to our stderr and to ``log_file`` as it arrives."""
    with log_file.open("wb") as log:
        assert process.stdout is not None
        while chunk := process.stdout.read1(4096):
            sys.stderr.buffer.write(chunk)
            sys.stderr.buffer.flush()
            log.write(chunk)


def _marker_seconds(marker: Path) -> float:
    """How long a finished step took, as its done marker recorded it (0 for a marker without it)."""
    try:
        return float(json.loads(marker.read_text())["seconds"])
    except (ValueError, KeyError, TypeError):
        return 0.0


def run_step(step: Step, root: Path, env: dict[str, str], redo: bool) -> StepResult:
    """Run ``step`` under ``root`` unless its done marker exists (and ``redo`` is false)."""
    out = root / step.name
    marker = out / DONE_MARKER
    if marker.exists() and not redo:
        logging.info(
            "[%s] already done (%s); skipping. Pass --redo=%s to run it again.", step.name, out, step.name
        )
        return StepResult(step.name, ran=False, seconds=_marker_seconds(marker), output_dir=out)
    log_file = root / "logs" / f"{step.name}.log"
    if out.exists():  # an unfinished or redone run: keep it and its log for the user, never delete them
        kept = out.with_name(f"{out.name}.previous-{time.strftime('%Y%m%d-%H%M%S')}")
        out.rename(kept)
        if log_file.is_file():
            log_file.rename(kept / log_file.name)
        state = "finished" if (kept / DONE_MARKER).exists() else "unfinished"
        logging.warning("[%s] moved the earlier %s output and its log to %s", step.name, state, kept)
    log_file.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if step.function is not None:
        logging.info("[%s] %s", step.name, step.description)
        out.mkdir(parents=True)
        step.function(out)
    else:
        argv = step.command(out)
        logging.info("[%s] %s\n  $ %s", step.name, step.description, " ".join(argv))
        process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
        _stream(process, log_file)
        if process.wait() != 0:
            raise RuntimeError(
                f"step '{step.name}' failed with exit code {process.returncode}; its log is {log_file}. "
                "Fix the cause and rerun: finished steps are not redone."
            )
    out.mkdir(parents=True, exist_ok=True)
    seconds = time.perf_counter() - start
    marker.write_text(
        json.dumps({"finished": time.strftime("%Y-%m-%dT%H:%M:%S"), "seconds": round(seconds, 1)})
    )
    return StepResult(step.name, ran=True, seconds=seconds, output_dir=out, log_file=log_file)


def demo_environment() -> dict[str, str]:
    """The environment every step runs in: offline Hub, headless MuJoCo."""
    env = dict(os.environ)
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@dataclass
class DemoConfig:
    """Options of ``contactguard-demo``.

    Attributes:
        output_dir: where every step writes its folder, the logs and ``report.md``. Default ``outputs/demo``.
        world_model_config: the ``lerobot-train --config_path`` file. Default: the package's
            ``configs/contactguard_wm_cpu.json``.
        train_steps: lerobot-train steps of each world model; None keeps the config's. Default None.
        predictor_steps: steps of the second stage (``contactguard-train-predictor``: the predictor on cached
            latents of every non-test episode), evaluated every 25 steps on held-out episodes; None keeps that
            command's default. Default 50: in 100-step runs the held-out error at K was lowest at step 25
            and rose after it on both benchmark seeds (seed 0: 0.497 -> 0.651 at step 100; seed 4242: 0.336
            -> 0.343; 2026-12-16, in the report of that step), and the warm-up (100 steps) makes the first 50
            steps the same in both budgets; the kept weights are those of the lowest held-out error.
        forecaster: fit the world model's (linear) forecaster of z_{t+K} in the second stage
            (``--forecaster.fit=true``); the guard then reads its forecast instead of the rollout's last
            latent. Default True: on both benchmark seeds the rollout's z_hat_{t+K} read the outcome no better
            than z_t, the forecast did (docs/results.md, "Where the rollout loses the outcome").
        k_pre: frames before the gripper closure at which the guard decides (``contactguard-fit --k_pre``, and
            the forecaster's anchor, ``--forecaster.k_pre``). Default 15, the paper's (0.6 s at 25 Hz): at 5 the
            closed-loop decisions separated the outcomes better on both benchmark seeds but the seed-0 guard fell
            below Current latent on its test split (docs/results.md, "Tried on 2026-12-18").
        fit_on: what contactguard-fit fits the probe on (``--fit_on``): ``future``, the training attempts' real
            z_{t+K}, or ``forecast``, their forecasts (the paper's). Default ``future``: the second stage fits
            the forecaster on the training episodes too, so their forecasts partly recall their futures; in
            the forecaster study (training and validation attempts only) the probe fit on the real futures
            read cross-fitted forecasts better on all three benchmark seeds (CV 0.743 / 0.802 / 0.764 against
            0.727 / 0.794 / 0.750; docs/results.md, "The probe fit on the real future latent").
        tau_from: where contactguard-fit chooses tau (``--tau_from``): ``val``, the 40 validation attempts
            (the paper's), or ``out_of_fold``, out-of-fold scores of the 200 training and validation attempts,
            cross-fitted (``--cross_fit``, passed with it when the forecaster is fit). Default ``out_of_fold``:
            the forecaster was fit on the validation episodes too, so their forecasts read the outcome better
            than a new episode's do (validation AUC 0.843 / 0.866 / 0.891 on benchmark seeds 0 / 4242 / 7, the
            cross-fitted out-of-fold scores 0.828 / 0.793 / 0.792; docs/results.md, "Tau from out-of-fold
            scores").
        variants: also train the single-view and with-state world models for those two baselines (each as
            long as the main one). Default False: without them their rows say "not run".
        closed_loop_episodes: seeded episodes of the closed-loop comparison (lerobot-eval seeds 0 ..
            n - 1). Default 80: the first 40 hold 15 failures, so there one failure is 6.7 points of the
            prevented share and one false abort 4 of the false-abort rate; seeds 0 .. 79 hold 30 and 50,
            halving both, for about 2 minutes more on 2 cores (an 80-episode closed loop took 252 s, 40 took
            120-143 s; docs/results.md, "The closed loop on 80 episodes by default").
        closed_loop_modes: abort modes the closed loop runs (each on every episode, next to the unguarded
            run). Default ``["hold", "replan"]``: ``hold`` scores the vetoes (prevented failures, false aborts
            against the unguarded outcome), ``replan`` what they buy: a vetoed chunk is replaced by a re-sample
            of the base policy that the guard passes (docs/results.md, "Replan: what a veto buys").
        closed_loop_max_episode_s: simulated seconds after which a closed-loop episode stops (s). Default 10:
            a scripted pick is judged within about 3 s (73 frames at 25 Hz on the default benchmark), and an
            episode the guard keeps vetoing runs to this limit with a decision every tick (at 20 s, the
            command's default, those episodes took most of the seed-0 closed loop's 1075 s on 2026-12-16).
        sim_args: extra ``contactguard-sim`` flags (e.g. ``["--probe_test_episodes=30"]``). Default none.
        train_args: extra ``lerobot-train`` flags of every world model the demo trains (e.g. ``["--seed=2000"]``
            for another first-stage run on the same benchmark). Default none. Flags the demo's own
            lerobot-train command sets are refused (``MANAGED_FLAGS`` names the demo option for some: use
            ``train_steps``, ``output_dir`` or ``world_model_config``).
        predictor_args: extra ``contactguard-train-predictor`` flags (e.g.
            ``["--forecaster.plan_residual=true"]`` or ``["--forecaster.landmarks=1024"]``, the forecaster forms
            docs/results.md tried). Default none. Flags the demo sets itself are refused: use
            ``predictor_steps``, ``k_pre`` or ``forecaster``.
        fit_args: extra ``contactguard-fit`` flags (e.g. ``["--probe.C_grid=[0.01,0.1,1.0]"]``: C chosen on the
            out-of-fold forecasts). Default none. Flags the demo sets itself are refused: use ``k_pre``,
            ``fit_on`` or ``tau_from``.
        eval_args: extra ``contactguard-eval`` flags (e.g. ``["--baselines.C_grid=[0.01,0.1,1.0]"]``: every
            baseline at its own C). Default none. Flags the demo sets itself are refused.
        redo: steps to run again although they finished (their old output is kept aside). Default none.
    """

    output_dir: Path = Path("outputs/demo")
    world_model_config: Path | None = None
    train_steps: int | None = None
    predictor_steps: int | None = 50
    forecaster: bool = True
    k_pre: int = 15
    fit_on: str = "future"
    tau_from: str = "out_of_fold"
    variants: bool = False
    closed_loop_episodes: int = 80
    closed_loop_modes: list[str] = field(default_factory=lambda: ["hold", "replan"])
    closed_loop_max_episode_s: float = 10.0
    sim_args: list[str] = field(default_factory=list)
    train_args: list[str] = field(default_factory=list)
    predictor_args: list[str] = field(default_factory=list)
    fit_args: list[str] = field(default_factory=list)
    eval_args: list[str] = field(default_factory=list)
    redo: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.output_dir = Path(self.output_dir)
        if self.world_model_config is None:
            self.world_model_config = config_path("contactguard_wm_cpu")
        self.world_model_config = Path(self.world_model_config)
        if not self.world_model_config.is_file():
            raise FileNotFoundError(
                f"world_model_config {self.world_model_config} does not exist; pass "
                "--world_model_config=path/to/contactguard_wm_cpu.json (the package ships it: lerobot_contactguard/configs/)."
            )
        for name in ("train_steps", "predictor_steps"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)} must be >= 1.")
        if not 0 <= self.k_pre < 30:
            raise ValueError(f"k_pre={self.k_pre} frames must be in 0..29 (the guard's horizon K is 30).")
        if self.fit_on not in FIT_ON:
            raise ValueError(
                f"fit_on={self.fit_on!r} must be one of {list(FIT_ON)} (contactguard-fit --fit_on)."
            )
        if self.tau_from not in TAU_FROM:
            raise ValueError(
                f"tau_from={self.tau_from!r} must be one of {list(TAU_FROM)} (contactguard-fit --tau_from)."
            )
        if self.closed_loop_episodes < 1:
            raise ValueError(f"closed_loop_episodes={self.closed_loop_episodes} must be >= 1.")
        if not self.closed_loop_max_episode_s > 0:
            raise ValueError(f"closed_loop_max_episode_s={self.closed_loop_max_episode_s} s must be > 0.")
        for name in PASS_THROUGH:
            _check_extra_flags(self, name)
        unknown = sorted(set(self.redo) - set(STEP_NAMES))
        if unknown:
            raise ValueError(f"redo names unknown steps {unknown}; the steps are {list(STEP_NAMES)}.")


PASS_THROUGH = {
    "sim_args": "simulate",
    "train_args": "train_world_model",
    "predictor_args": "train_predictor",
    "fit_args": "fit",
    "eval_args": "evaluate",
}
"""Per pass-through option, the step whose command takes its flags."""
MANAGED_FLAGS = {
    "sim_args": {"--output_dir": "output_dir"},
    "train_args": {
        "--config_path": "world_model_config",
        "--output_dir": "output_dir",
        "--steps": "train_steps",
    },
    "predictor_args": {
        "--output_dir": "output_dir",
        "--training.steps": "predictor_steps",
        "--forecaster.fit": "forecaster",
        "--forecaster.k_pre": "k_pre",
    },
    "fit_args": {
        "--output_dir": "output_dir",
        "--k_pre": "k_pre",
        "--fit_on": "fit_on",
        "--tau_from": "tau_from",
    },
    "eval_args": {"--output_dir": "output_dir"},
}
"""Per pass-through option, the demo options that set a flag of its command. A flag is refused when the demo's
command sets it (read from the built argv, so the refusal cannot drift from the command) or when it is listed
here (``--steps`` also when ``train_steps`` is left to the config); the option named here goes into the error."""


def _check_extra_flags(cfg: DemoConfig, name: str) -> None:
    """Raises ValueError naming the flag when ``cfg.<name>`` (``--key=value`` each) is not a list of flags or
    sets one that the demo sets itself: one its own command for that step already has, or one of
    ``MANAGED_FLAGS[name]``."""
    flags = getattr(cfg, name)
    for flag in flags:
        if not isinstance(flag, str) or not flag.startswith("--") or "=" not in flag:
            raise ValueError(f"{name} takes flags of the form '--key=value'; got {flag!r}.")
    if not flags:
        return
    own = _own_flags(cfg, PASS_THROUGH[name])
    for flag in flags:
        key = flag.split("=", 1)[0]
        if key in MANAGED_FLAGS[name] or key in own:
            option = MANAGED_FLAGS[name].get(key)
            source = f"from {option}" if option else f"its {PASS_THROUGH[name]} command has {own[key]!r}"
            raise ValueError(f"{name}: {key} is set by contactguard-demo itself ({source}); drop {flag!r}.")


def _own_flags(cfg: DemoConfig, step: str) -> dict[str, str]:
    """``--key`` -> ``--key=value`` of every flag the demo's own command for ``step`` sets (no extra flags)."""
    bare = replace(cfg, **{name: [] for name in PASS_THROUGH})
    command = next(s for s in build_steps(bare) if s.name == step).command(cfg.output_dir / step)
    return {arg.split("=", 1)[0]: arg for arg in command[1:] if arg.startswith("--")}


STEP_NAMES = (
    "simulate",
    "train_world_model",
    "train_predictor",
    "train_single_view",
    "train_with_state",
    "attempts",
    "fit",
    "evaluate",
    "closed_loop",
    "package",
)
WORLD_MODEL = "checkpoints/last/pretrained_model"


def variant_config(cfg: DemoConfig, name: str, policy: dict) -> Path:
    """``<output_dir>/configs/<name>.json``: the world-model config with ``policy`` fields replaced.

    Overrides go into a config file rather than onto the command line: next to ``--config_path``, draccus
    does not parse list-valued flags such as ``--policy.camera_keys=[...]``."""
    config = json.loads(Path(cfg.world_model_config).read_text())
    config["policy"].update(policy)
    path = cfg.output_dir / "configs" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(config, indent=4) + "\n")
    return path


def _train(cfg: DemoConfig, name: str, policy: dict | None = None) -> Callable[[Path], list[str]]:
    data = cfg.output_dir / "simulate" / "world_model"
    steps = [] if cfg.train_steps is None else [f"--steps={cfg.train_steps}"]

    def command(out: Path) -> list[str]:
        config = variant_config(cfg, name, policy) if policy else cfg.world_model_config
        return [
            console_script("lerobot-train"),
            f"--config_path={config}",
            "--dataset.repo_id=local/contactguard_sim_world_model",
            f"--dataset.root={data}",
            f"--output_dir={out}",
            "--policy.push_to_hub=false",
            *steps,
            *cfg.train_args,
        ]

    return command


def build_steps(cfg: DemoConfig) -> list[Step]:
    """The pipeline, in order; each step reads only what earlier steps wrote under ``cfg.output_dir``."""
    root = cfg.output_dir
    data = root / "simulate"
    guard_dir = root / "fit"
    world_model = root / "train_predictor"
    unlabelled = ",".join(str(data / s) for s in ("world_model", "probe_train", "probe_val"))
    predictor_steps = [] if cfg.predictor_steps is None else [f"--training.steps={cfg.predictor_steps}"]
    predictor_steps.append("--training.eval_every=25")
    if cfg.forecaster:
        predictor_steps += [
            "--forecaster.fit=true",
            f"--forecaster.k_pre={cfg.k_pre}",
            "--trigger.preset=aloha_sim",
        ]
    splits = {f"--{s}.root={data / f'probe_{s}'}" for s in ("train", "val")}
    cross_fit = [f"--cross_fit={world_model}"] if cfg.forecaster else []  # its CV scores unseen episodes
    variants = []
    if cfg.variants:
        variants = [
            f"--baselines.single_view_world_model={root / 'train_single_view' / WORLD_MODEL}",
            f"--baselines.state_world_model={root / 'train_with_state' / WORLD_MODEL}",
        ]
    steps = [
        Step(
            "simulate",
            "generate the simulated grasp benchmark (world-model and labelled probe splits)",
            command=lambda out: [console_script("contactguard-sim"), f"--output_dir={out}", *cfg.sim_args],
        ),
        Step(
            "train_world_model",
            "train the contactguard_wm world model with lerobot-train",
            command=_train(cfg, "train_world_model"),
        ),
        Step(
            "train_predictor",
            "train the predictor on cached latents of every non-test episode (second stage)",
            command=lambda out: [
                console_script("contactguard-train-predictor"),
                f"--world_model={root / 'train_world_model'}",
                f"--datasets=[{unlabelled}]",
                f"--output_dir={out}",
                *predictor_steps,
                *cfg.predictor_args,
            ],
        ),
    ]
    if cfg.variants:
        steps += [
            Step(
                "train_single_view",
                "train the single-view world model (baseline)",
                command=_train(cfg, "train_single_view", {"camera_keys": ["observation.images.top"]}),
            ),
            Step(
                "train_with_state",
                "train the world model with proprioceptive state (baseline)",
                command=_train(cfg, "train_with_state", {"use_state": True}),
            ),
        ]
    steps += [
        Step(
            "attempts",
            "list the grasp attempts of the held-out test split",
            command=lambda out: [
                console_script("contactguard-attempts"),
                f"--dataset.root={data / 'probe_test'}",
                "--trigger.preset=aloha_sim",
                "--labels.source=sim",
                f"--output={out / 'attempts.json'}",
            ],
        ),
        Step(
            "fit",
            "fit the failure probe and tau, write the guard directory",
            command=lambda out: [
                console_script("contactguard-fit"),
                f"--world_model={world_model}",
                *sorted(splits),
                "--labels.source=sim",
                "--trigger.preset=aloha_sim",
                "--task=pick up the cube (simulated ALOHA)",
                f"--k_pre={cfg.k_pre}",
                f"--fit_on={cfg.fit_on}",
                f"--tau_from={cfg.tau_from}",
                *(cross_fit if cfg.tau_from == "out_of_fold" else []),
                f"--output_dir={out}",
                *cfg.fit_args,
            ],
        ),
        Step(
            "evaluate",
            "offline metrics, baselines, ablations and cross-validation on held-out attempts",
            command=lambda out: [
                console_script("contactguard-eval"),
                f"--guard={guard_dir}",
                f"--test=[{data / 'probe_test'}]",
                f"--train=[{data / 'probe_train'}]",
                f"--val=[{data / 'probe_val'}]",
                "--labels.source=sim",
                *variants,
                *cross_fit,
                f"--output_dir={out}",
                *cfg.eval_args,
            ],
        ),
        Step(
            "closed_loop",
            "the scripted policy with and without the guard in closed loop",
            command=lambda out: [
                console_script("contactguard-closed-loop"),
                f"--guard_dir={guard_dir}",
                f"--n_episodes={cfg.closed_loop_episodes}",
                f"--abort_modes=[{','.join(cfg.closed_loop_modes)}]",
                f"--max_episode_s={cfg.closed_loop_max_episode_s}",
                f"--output_dir={out}",
            ],
        ),
        Step(
            "package",
            "the Hub-ready guard with its results on the model card",
            function=lambda out: package_guard(guard_dir, root / "evaluate", root / "closed_loop", out),
        ),
    ]
    return steps


def package_guard(guard_dir: Path, eval_dir: Path, closed_loop_dir: Path, out: Path) -> None:
    """Load the fitted guard, put the offline and closed-loop numbers on its card, save it to ``out``."""
    from lerobot_contactguard.guard import ContactGuard

    guard = ContactGuard.from_pretrained(guard_dir)
    metrics = json.loads((eval_dir / "metrics.json").read_text())
    closed = json.loads((closed_loop_dir / "closed_loop.json").read_text())
    guard.metadata.offline_metrics = headline_offline_metrics(metrics)
    guard.metadata.closed_loop = headline_closed_loop(closed)
    guard.save_pretrained(out)


def headline_offline_metrics(metrics: dict) -> dict[str, float]:
    """The guard's held-out numbers and the ablation AUCs from contactguard-eval's ``metrics.json``."""
    guard_row = next(r for r in metrics["held_out"] if r["name"] == metrics["guard"])
    keys = ("auc", "balanced_accuracy", "precision", "recall", "false_abort_rate")
    out = {f"test_{k}": float(guard_row[k]) for k in keys if guard_row.get(k) is not None}
    out |= {f"auc_{k.lower()}": float(v) for k, v in metrics["ablation_aucs"].items() if v is not None}
    return out


def headline_closed_loop(closed: dict) -> dict[str, float]:
    """Every numeric closed-loop metric, as ``<abort mode>.<metric>``."""
    return {
        f"{mode}.{key}": float(value)
        for mode, values in closed["metrics"].items()
        for key, value in values.items()
        if isinstance(value, int | float) and not isinstance(value, bool) and value == value
    }


def _embed(markdown_file: Path, root: Path) -> list[str]:
    """A sub-report's lines, headings two levels down, image and file links re-rooted at ``root``."""
    if not markdown_file.is_file():
        return [f"_{markdown_file} is missing: its step did not run._", ""]
    rel = markdown_file.parent.relative_to(root)
    text = markdown_file.read_text()
    text = re.sub(r"^(#+) ", r"##\1 ", text, flags=re.MULTILINE)
    text = re.sub(r"\]\((?!https?://|/)([^)]+)\)", lambda m: f"]({rel / m.group(1)})", text)
    return [*text.splitlines(), ""]


def _last_training_line(log_file: Path) -> str:
    """lerobot-train's last progress line (step, loss, ...) from a step log, or a note that there is none."""
    if not log_file.is_file():
        return "no training log"
    text = log_file.read_text(errors="replace")
    lines = [
        line[line.index("step:") :]
        for line in re.split(r"[\r\n]", text)
        if "step:" in line and "loss:" in line
    ]
    return f"`{lines[-1].strip()}`" if lines else "no loss line in the training log"


def write_report(cfg: DemoConfig, results: list[StepResult]) -> Path:
    """``<output_dir>/report.md``: the steps and their times, then each step's own report."""
    import platform

    root = cfg.output_dir
    cpu = f"{os.cpu_count()} CPU cores, {platform.machine()}, {platform.system()}"
    lines = [
        "# ContactGuard on the simulated grasp benchmark",
        "",
        f"Made by `contactguard-demo --output_dir={root}` on {time.strftime('%Y-%m-%d %H:%M')} ({cpu}).",
        "",
        "| step | ran now | seconds | output |",
        "|---|---|---|---|",
        *(
            f"| {r.name} | {'yes' if r.ran else 'no (done before)'} | {r.seconds:.0f} | `{r.output_dir}` |"
            for r in results
        ),
        "",
        "## The simulated benchmark",
        "",
        *_embed(root / "simulate" / "report" / "report.md", root),
        "## World models (lerobot-train)",
        "",
        *(
            f"- `{name}`: {_last_training_line(root / 'logs' / f'{name}.log')}"
            for name in ("train_world_model", "train_single_view", "train_with_state")
            if (root / name).exists()
        ),
        "",
        "The guard's world model then trains its predictor on cached latents (`contactguard-train-predictor`); "
        "the single-view and with-state baselines keep their lerobot-train predictors.",
        "",
        *_embed(root / "train_predictor" / "report.md", root),
        "## Offline evaluation on held-out attempts",
        "",
        *_embed(root / "evaluate" / "report.md", root),
        "## Closed loop",
        "",
        *_embed(root / "closed_loop" / "closed_loop.md", root),
        "## The guard, ready for the Hub",
        "",
        f"`{root / 'package'}` holds the guard with its model card (`README.md`). Load it with "
        f'`ContactGuard.from_pretrained("{root / "package"}")`, publish it with `.push_to_hub("org/name")`.',
        "",
    ]
    path = root / "report.md"
    path.write_text("\n".join(lines))
    return path


def run_demo(cfg: DemoConfig) -> Path:
    """Run every step (skipping finished ones) and write the report; returns its path."""
    from tqdm import tqdm

    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    env = demo_environment()
    steps = build_steps(cfg)
    results = []
    for step in tqdm(steps, desc="contactguard-demo", unit="step"):
        results.append(run_step(step, cfg.output_dir, env, redo=step.name in cfg.redo))
    return write_report(cfg, results)
