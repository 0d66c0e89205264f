"""The ``lerobot-train --config_path`` files of the world model, shipped inside the package (package data):
``contactguard_wm_paper`` (the paper's settings), ``contactguard_wm_cpu`` (a CPU budget: 64 px, 400 steps of a
cosine schedule of 800 that lerobot shortens to the run; what ``contactguard-demo`` trains) and
``contactguard_wm_cpu48`` (48 px and 800 steps, the CPU default until 2026-12-22 14:40). The 64 px file ran 800
steps until 2026-12-22 evening (``--steps=800`` reproduces it). The sizes are compared on three benchmark seeds in
docs/results.md, "The CPU default at 64 px", the step counts in "400 first-stage steps".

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
