"""The lerobot-train config files ship inside the package: found through importlib.resources, as an installed
wheel finds them, and declared as package data so that a wheel carries them."""

import json
import tomllib
from importlib.resources import files
from pathlib import Path

import pytest
from helpers.paths import REPO_ROOT

from lerobot_contactguard.configs import config_names, config_path

SHIPPED = ["contactguard_wm_cpu", "contactguard_wm_cpu48", "contactguard_wm_paper"]


def test_every_config_is_found_through_importlib_resources():
    assert config_names() == SHIPPED
    for name in SHIPPED:
        resource = files("lerobot_contactguard.configs") / f"{name}.json"
        assert resource.is_file() and config_path(name) == Path(str(resource))
        assert '"type": "contactguard_wm"' in config_path(name).read_text()


def test_the_48_px_config_is_the_cpu_one_at_48_px():
    """The CPU config moved from 48 to 64 px (docs/results.md, "The CPU default at 64 px") and nothing else since:
    the 48 px file reproduces the results quoted before. The 64 px file's steps went from 800 to 400 and back to
    800 once the benchmark's frames loaded from video ("400 first-stage steps", "A video benchmark and an 800-step
    first stage"); its cosine schedule spans the 800 steps, which a shorter ``--steps`` run shortens."""
    cpu, cpu48 = (
        json.loads(config_path(n).read_text()) for n in ("contactguard_wm_cpu", "contactguard_wm_cpu48")
    )
    assert (cpu["policy"]["image_size"], cpu48["policy"]["image_size"]) == (64, 48)
    assert cpu["steps"] == cpu48["steps"] == cpu["policy"]["scheduler_decay_steps"] == 800
    cpu48["policy"]["image_size"] = 64
    assert cpu48 == cpu


def test_an_unknown_config_names_the_shipped_ones():
    with pytest.raises(
        FileNotFoundError, match=r"no shipped config 'gpu'; the package has \['contactguard_wm_cpu'"
    ):
        config_path("gpu")


def test_the_wheel_carries_the_configs_as_package_data():
    """pyproject's setuptools package-data globs match every shipped config file."""
    pyproject = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["lerobot_contactguard"]
    package = REPO_ROOT / "lerobot_contactguard"
    declared = {path for pattern in patterns for path in package.glob(pattern)}
    assert {config_path(name) for name in SHIPPED} <= declared
