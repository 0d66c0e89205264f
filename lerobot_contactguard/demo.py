"""The end-to-end pipeline on the built-in simulated benchmark, as resumable steps.

Each step runs one of the project's (or lerobot's) own command-line tools in a subprocess, exactly as a
user would type it, with its output streamed to the terminal and to ``<output_dir>/logs/<step>.log``. A
step that finished leaves ``<output_dir>/<step>/.done``; a rerun skips it unless asked to redo it.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

DONE_MARKER = ".done"


@dataclass(frozen=True)
class Step:
    """One pipeline step: a name, the command that does it, and what it leaves behind.

    Attributes:
        name: short step name; also the name of its output folder under the demo's output directory.
        command: builds the argv from the step's output folder.
        description: one line for the progress log.
    """

    name: str
    command: Callable[[Path], list[str]]
    description: str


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


def run_step(step: Step, root: Path, env: dict[str, str], redo: bool) -> StepResult:
    """Run ``step`` under ``root`` unless its done marker exists (and ``redo`` is false)."""
    out = root / step.name
    marker = out / DONE_MARKER
    if marker.exists() and not redo:
        logging.info("[%s] already done (%s); skipping. Pass --redo=%s to run it again.", step.name, out, step.name)
        return StepResult(step.name, ran=False, seconds=0.0, output_dir=out)
    log_file = root / "logs" / f"{step.name}.log"
    log_file.parent.mkdir(parents=True, exist_ok=True)
    argv = step.command(out)
    logging.info("[%s] %s\n  $ %s", step.name, step.description, " ".join(argv))
    start = time.perf_counter()
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    _stream(process, log_file)
    if process.wait() != 0:
        raise RuntimeError(
            f"step '{step.name}' failed with exit code {process.returncode}; its log is {log_file}. "
            "Fix the cause and rerun: finished steps are not redone."
        )
    out.mkdir(parents=True, exist_ok=True)
    marker.write_text(f"{time.strftime('%Y-%m-%dT%H:%M:%S')}\n")
    return StepResult(step.name, ran=True, seconds=time.perf_counter() - start, output_dir=out, log_file=log_file)


def demo_environment() -> dict[str, str]:
    """The environment every step runs in: offline Hub, headless MuJoCo."""
    env = dict(os.environ)
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env
