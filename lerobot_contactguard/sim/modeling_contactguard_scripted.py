"""ContactGuardScriptedPolicy: the benchmark's scripted pick planner behind lerobot's policy API.

Per episode (``observation.environment_state`` frame 0) it draws the grasp perturbation from the episode
seed and plans the whole grasp with ``ScriptedPickPolicy`` (inverse kinematics on the scene's arm model).
``select_action`` queues ``n_action_steps`` actions of each chunk, as ACT does, so a run under
``lerobot-eval`` executes exactly the episodes ``contactguard-sim`` records for the same episode seed.

Two ways a guarded policy (``contactguard_guarded``) uses it after a veto:

- ``predict_action_chunk`` called directly (``replan``: "sample the base policy again") is a fresh sample:
  a new perturbation drawn from the episode seed and the sample count, planned from the measured state.
- ``reset()`` within an episode drops the queue (``hold``, ``pause_resume``, after a re-sample). The next
  chunk resumes the plan where the executed actions left it (blending from the measured arm over
  ``planner.blend_frames``), which the policy reads from the action the env
  applied last (``observation.environment_state``): at the step the veto replaced (``hold``), after the steps
  the guarded policy ran itself (``pause_resume`` resumes the vetoed chunk through its closure, an accepted
  re-sample runs).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from torch import Tensor

from .configuration_contactguard_scripted import ContactGuardScriptedConfig
from .env import ENV_STATE_NAMES
from .episode import sample_cube_position
from .scene import AlohaScene
from .scripted_policy import RIGHT_ARM, RIGHT_GRIPPER, ScriptedPickPolicy

_SEED, _FRAME = ENV_STATE_NAMES.index("episode_seed"), ENV_STATE_NAMES.index("frame")
_APPLIED = slice(_FRAME + 1, None)
RESYNC_GRIPPER_WEIGHT = 10.0
"""Weight of the gripper command's difference (normalised) against the arm's joint distance (rad)."""
RESYNC_TOLERANCE = 1e-3
"""Steps whose resync cost is within this of the best count as equal; the earliest is taken."""


class ContactGuardScriptedPolicy(PreTrainedPolicy):
    """The scripted pick policy; one environment at a time (batch size 1).

    Attributes:
        samples: fresh samples drawn this episode (direct ``predict_action_chunk`` calls).
    """

    config_class = ContactGuardScriptedConfig
    name = "contactguard_scripted"

    def __init__(self, config: ContactGuardScriptedConfig, **kwargs: Any):  # dataset_stats/meta: unused
        super().__init__(config)
        config.validate_features()
        self._scene = AlohaScene(config.scene)  # the arm model for inverse kinematics; never stepped
        self.planner = ScriptedPickPolicy(self._scene.physics, config.scene.fps, config.planner)
        self.register_buffer("_anchor", torch.zeros(0), persistent=False)  # follows .to(device)
        self._episode_seed: int | None = None
        self._from_select = False
        self._chunk_frame = 0
        self.samples = 0
        self.reset()

    def reset(self) -> None:
        """Drops the queued actions; the plan carries on within the episode (see the module docstring)."""
        self._queue: list[np.ndarray] = []
        self._resync = True

    # ----- lerobot's policy API ------------------------------------------------------------------------
    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """(1, 14) the next action of the plan, in robot units."""
        if not self._queue:
            self._from_select = True
            try:
                chunk = self.predict_action_chunk(batch)  # through any wrapper on the instance
            finally:
                self._from_select = False
            self._queue = list(chunk[0, : self.config.n_action_steps].cpu().numpy())
        return torch.from_numpy(self._queue.pop(0))[None].to(self._anchor.device)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """(1, chunk_size, 14) the plan's next chunk (from ``select_action``), or a fresh sample (direct call)."""
        state, env_state = self._read(batch)
        seed, frame = int(env_state[_SEED]), int(env_state[_FRAME])
        new_episode = self._episode_seed != seed or frame < self._chunk_frame
        resume = self._resync or not self._from_select  # the arm may have left the plan: blend from it
        if new_episode or (frame == 0 and self._from_select):
            self._start_episode(state, env_state, seed)
        elif not self._from_select:
            self._sample_again(state, env_state, seed)
        elif self._resync:
            self._clock = self._resumed_clock(env_state[_APPLIED])
        self._resync = False
        chunk = self.planner.plan_chunk(state, self._clock, resume)  # (chunk_size, 14)
        self._chunk, self._chunk_start, self._chunk_frame = chunk, self._clock, frame
        self._clock += self.config.n_action_steps
        return torch.from_numpy(chunk)[None].to(self._anchor.device)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        raise NotImplementedError("contactguard_scripted is planned, not trained.")

    def get_optim_params(self) -> dict:
        raise NotImplementedError("contactguard_scripted is planned, not trained.")

    # ----- planning ------------------------------------------------------------------------------------
    def _read(self, batch: dict[str, Tensor]) -> tuple[np.ndarray, np.ndarray]:
        """(14,) measured state and (5,) environment state of the batch's only environment."""
        missing = [key for key in (OBS_STATE, OBS_ENV_STATE) if key not in batch]
        if missing:
            raise KeyError(
                f"contactguard_scripted needs {missing} in the observation (the contactguard_aloha env's "
                f"agent_pos and environment_state); got {sorted(batch)}."
            )
        state, env_state = batch[OBS_STATE], batch[OBS_ENV_STATE]
        if state.shape[0] != 1:
            raise ValueError(
                f"contactguard_scripted runs one environment at a time; got batch size {state.shape[0]} "
                "(lerobot-eval: --eval.batch_size=1)."
            )
        return state[0].cpu().double().numpy(), env_state[0].cpu().double().numpy()

    def _start_episode(self, state: np.ndarray, env_state: np.ndarray, seed: int) -> None:
        self._episode_seed, self.samples = seed, 0
        self._start_state = state.copy()
        self._plan(state, env_state, seed, sample=0)

    def _sample_again(self, state: np.ndarray, env_state: np.ndarray, seed: int) -> None:
        """A fresh grasp from the measured right arm; every other joint keeps its episode-start command."""
        self.samples += 1
        start = self._start_state.copy()
        start[RIGHT_ARM] = state[RIGHT_ARM]
        self._plan(start, env_state, seed, sample=self.samples)

    def _plan(self, state: np.ndarray, env_state: np.ndarray, seed: int, sample: int) -> None:
        _, perturbation = self.config.perturbations.draw(seed, sample)
        self.planner.reset(state, _cube_position(env_state, seed), perturbation, seed + sample)
        self._clock = 0

    def _resumed_clock(self, applied: np.ndarray) -> int:
        """The plan step after the one the env applied last (``applied``, 14-d): the earliest row of the last
        chunk whose right arm and gripper command are nearest ``applied``'s (the gripper weighted by
        ``RESYNC_GRIPPER_WEIGHT``). A hold (the arm where it was, the gripper open) maps to the row before the
        vetoed one; rows the guarded policy ran itself map to themselves."""
        rows = self._chunk  # (chunk_size, 14) as handed out
        arm = np.linalg.norm(rows[:, RIGHT_ARM] - applied[RIGHT_ARM], axis=1)  # (chunk_size,)
        grip = np.abs(rows[:, RIGHT_GRIPPER] - applied[RIGHT_GRIPPER])  # (chunk_size,)
        cost = arm + RESYNC_GRIPPER_WEIGHT * grip
        return self._chunk_start + int(np.flatnonzero(cost <= cost.min() + RESYNC_TOLERANCE)[0]) + 1


def _cube_position(env_state: np.ndarray, seed: int) -> np.ndarray:
    """(3,) the cube centre (m): the episode seed's, exactly as ``contactguard-sim`` places it (the
    observation's float32 copy would change the grasp by rounding); the observed pose must agree."""
    cube = sample_cube_position(seed)
    if np.abs(cube - env_state[:3]).max() > 1e-4:
        raise ValueError(
            f"observation.environment_state places the cube at {env_state[:3].round(4).tolist()} m, but episode "
            f"seed {seed} places it at {cube.round(4).tolist()} m: not a contactguard_aloha episode."
        )
    return cube


def save_scripted_policy(config: ContactGuardScriptedConfig, directory: str | Path) -> Path:
    """Writes a policy directory ``lerobot-eval --policy.path`` and ``contactguard-compose`` load: the
    config, its (empty) weights and its processors."""
    from lerobot.policies import make_pre_post_processors

    directory = Path(directory)
    ContactGuardScriptedPolicy(config).save_pretrained(directory)
    for pipeline in make_pre_post_processors(config):
        pipeline.save_pretrained(directory)
    return directory
