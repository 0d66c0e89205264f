"""Real guard directories for the closed-loop tests: a tiny contactguard_wm reading the sim's top camera and a
real FailureProbe fit on that world model's rollouts (``helpers.tiny_guard.tiny_guard``), saved with
``ContactGuard.save_pretrained`` at a chosen tau: 0 (every scored chunk is vetoed) or 1 (every one passes)."""

from pathlib import Path

from helpers.tiny_guard import tiny_guard, tiny_world_model
from lerobot_contactguard.sim.constants import SIM_FPS
from lerobot_contactguard.sim.scene import SceneConfig

CAMERA = "observation.images.top"
SCENE = SceneConfig(image_height=16, image_width=16, cameras=("top",))
"""One small camera keeps the per-tick rendering cheap."""


def save_guard(root: Path, tau: float, k_pre: int = 15, horizon: int = 30) -> Path:
    """Writes a guard directory at ``root`` whose probe threshold is ``tau``; returns ``root``."""
    world_model = tiny_world_model(cameras=[CAMERA])
    tiny_guard(world_model, tau=tau, save_to=root, k_pre=k_pre, horizon=horizon, fps=SIM_FPS // 2)
    return Path(root)
