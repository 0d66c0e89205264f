"""The ``lerobot-train --config_path`` files of the world model, shipped inside the package (package data):
``contactguard_wm_paper`` (the paper's settings), ``contactguard_wm_cpu`` (a CPU budget: 64 px, 800 steps of
an 800-step cosine schedule; what ``contactguard-demo`` trains) and ``contactguard_wm_cpu48`` (the same at 48 px,
the CPU default until 2026-12-22 14:40). The 64 px file ran 400 steps from 2026-12-22 evening until 2026-12-24,
while the benchmark's frames were PNG images (``--steps=400`` reproduces it). The sizes are compared on three
benchmark seeds in docs/results.md, "The CPU default at 64 px", the step counts in "400 first-stage steps" and
"A video benchmark and an 800-step first stage".

    from lerobot_contactguard.configs import config_path
    config_path("contactguard_wm_cpu")   # a Path: lerobot-train --config_path=<it>

From a clone of the repository the files are ``lerobot_contactguard/configs/<name>.json``.
"""

from importlib.resources import files
from pathlib import Path


def config_names() -> list[str]:
    """The names of the shipped config files (without ``.json``), sorted."""
    return sorted(f.name.removesuffix(".json") for f in files(__name__).iterdir() if f.name.endswith(".json"))


def config_path(name: str) -> Path:
    """The file of the shipped config ``name`` (e.g. ``"contactguard_wm_cpu"``), found as an installed wheel
    finds it (``importlib.resources``); FileNotFoundError names the shipped ones for any other name."""
    resource = files(__name__) / f"{name}.json"
    if not resource.is_file():
        raise FileNotFoundError(f"no shipped config '{name}'; the package has {config_names()}.")
    return Path(str(resource))
