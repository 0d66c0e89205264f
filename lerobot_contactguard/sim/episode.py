"""One simulated grasp episode: scene + scripted chunked policy + outcome tracker, in one process."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_contactguard.sim.outcome import GraspMonitor, Outcome, OutcomeConfig
from lerobot_contactguard.sim.perturbations import Perturbation, PerturbationDistribution
from lerobot_contactguard.sim.scene import CUBE_REST_Z, AlohaScene, SceneConfig
from lerobot_contactguard.sim.scripted_policy import ScriptedPickConfig, ScriptedPickPolicy


@dataclass
class EpisodeRecord:
    """Everything one episode produced, ready for a dataset writer."""

    seed: int
    mode: str
    """Perturbation mode that was drawn (``"preset"`` when the perturbation was given)."""
    perturbation: Perturbation
    cube_position: np.ndarray  # (3,) m
    images: dict[str, np.ndarray]  # camera -> (T, H, W, 3) uint8
    state: np.ndarray  # (T, 14) float32
    action: np.ndarray  # (T, 14) float32
    closure_frame: int
    outcome: Outcome


def sample_cube_position(seed: int) -> np.ndarray:
    """(3,) resting cube centre (m), from gym-aloha's transfer-cube pose sampler."""
    from gym_aloha.utils import sample_box_pose

    position = sample_box_pose(seed)[:3].copy()
    position[2] = CUBE_REST_Z
    return position


class EpisodeRunner:
    """Owns a scene and a scripted policy; runs seeded episodes one after the other."""

    def __init__(
        self,
        scene: SceneConfig,
        policy: ScriptedPickConfig,
        outcome: OutcomeConfig,
        n_action_steps: int,
    ):
        if not 1 <= n_action_steps <= policy.chunk_size:
            raise ValueError(
                f"n_action_steps={n_action_steps} must be in 1..chunk_size ({policy.chunk_size})."
            )
        self.scene = AlohaScene(scene)
        self.policy = ScriptedPickPolicy(self.scene.physics, scene.fps, policy)
        self.monitor = GraspMonitor(outcome, scene.fps)
        self.n_action_steps = n_action_steps

    def run(
        self,
        seed: int,
        distribution: PerturbationDistribution | None = None,
        perturbation: Perturbation | None = None,
    ) -> EpisodeRecord:
        """Simulate one episode; the perturbation is drawn from ``distribution`` unless one is given."""
        if (distribution is None) == (perturbation is None):
            raise ValueError("Give exactly one of distribution and perturbation.")
        mode = "preset"
        if distribution is not None:
            mode, perturbation = distribution.draw(seed)
        cube = sample_cube_position(seed)
        scene, policy = self.scene, self.policy
        scene.reset(cube)
        state = scene.state()
        policy.reset(state, cube, perturbation, seed)
        self.monitor.start(scene.cube_position())
        frames: dict[str, list[np.ndarray]] = {cam: [] for cam in scene.config.cameras}
        states, actions = [], []
        for tick in range(policy.n_frames):
            if tick % self.n_action_steps == 0:
                # (chunk_size, 14); only the first chunk blends from the measured arm, as under lerobot-eval
                chunk = policy.plan_chunk(state, tick, resume=tick == 0)
            action = chunk[tick % self.n_action_steps]
            for cam, image in scene.render().items():
                frames[cam].append(image)
            states.append(state)
            actions.append(action)
            scene.step(action)
            state = scene.state()
            self.monitor.update(action, scene.cube_position(), scene.contacts().n_fingers)
        outcome = self.monitor.outcome()
        if outcome is None:
            raise RuntimeError(f"Episode with seed {seed} ended without a judged closure ({perturbation}).")
        return EpisodeRecord(
            seed=seed,
            mode=mode,
            perturbation=perturbation,
            cube_position=cube,
            images={cam: np.stack(imgs) for cam, imgs in frames.items()},
            state=np.stack(states).astype(np.float32),
            action=np.stack(actions).astype(np.float32),
            closure_frame=self.monitor.closure_frame,
            outcome=outcome,
        )
