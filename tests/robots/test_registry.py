"""The preset registry: one file per robot, found by itself; robots/ is the package's lowest layer."""

import ast
import importlib
import sys
from pathlib import Path

import pytest

import lerobot_contactguard.robots as robots
from lerobot_contactguard.robots import ROBOT_PRESETS, TRIGGER_PRESETS

PACKAGE = Path(robots.__file__).resolve().parents[1]

UR5_FILE = """
from lerobot_contactguard.robots.presets import TriggerPreset

PRESETS = (TriggerPreset("ur5", ("finger.pos",), 0.2, False, 0.05, None, "a test arm"),)
"""


def test_every_robot_files_presets_are_registered():
    assert set(TRIGGER_PRESETS) == {"aloha_sim", "custom", "koch", "piper", "piper_dual", "so100", "so101"}
    assert set(ROBOT_PRESETS) == {"koch", "piper", "piper_dual", "so100", "so101"}
    assert all(name == preset.name for name, preset in TRIGGER_PRESETS.items())
    assert all(robot.trigger_preset in TRIGGER_PRESETS for robot in ROBOT_PRESETS.values())


@pytest.fixture
def extra_robot_dir(tmp_path, monkeypatch):
    """A folder searched as part of ``lerobot_contactguard.robots``; its modules are forgotten afterwards."""
    monkeypatch.setattr(robots, "__path__", [*robots.__path__, str(tmp_path)])
    yield tmp_path
    for name in [m for m in sys.modules if m.startswith("lerobot_contactguard.robots.") and "ur5" in m]:
        del sys.modules[name]
    importlib.invalidate_caches()


def test_adding_a_robot_is_adding_one_file(extra_robot_dir):
    (extra_robot_dir / "ur5.py").write_text(UR5_FILE)
    triggers, _ = robots._registries()
    assert triggers["ur5"].close_threshold == 0.2 and not triggers["ur5"].closed_below
    assert set(triggers) == {*TRIGGER_PRESETS, "ur5"}


def test_a_preset_name_given_twice_names_both_files(extra_robot_dir):
    (extra_robot_dir / "ur5_copy.py").write_text(UR5_FILE.replace('"ur5"', '"so101"'))
    with pytest.raises(ValueError, match=r"'so101' is defined in .*lerobot_arms and .*ur5_copy"):
        robots._registries()


def test_a_robot_file_without_presets_is_named(extra_robot_dir):
    (extra_robot_dir / "ur5_empty.py").write_text("GRIPPER = 'finger.pos'\n")
    with pytest.raises(TypeError, match=r"ur5_empty must list its presets in a tuple `PRESETS`"):
        robots._registries()


def _imports(folder: Path) -> dict[str, set[str]]:
    """file -> the lerobot_contactguard modules it imports (absolute or relative)."""
    package, found = ["lerobot_contactguard", folder.name], {}
    for path in folder.glob("*.py"):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = ".".join(package[: len(package) + 1 - node.level]) if node.level else ""
                names.add(".".join(part for part in (base, node.module) if part))
            elif isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
        found[path.name] = {n for n in names if n.startswith("lerobot_contactguard")}
    return found


def test_robots_import_nothing_above_them_and_attempts_no_sim():
    above = {
        f: m
        for f, m in _imports(PACKAGE / "robots").items()
        if any(not n.startswith(f"{robots.__name__}") for n in m)
    }
    assert above == {}
    into_sim = {f: m for f, m in _imports(PACKAGE / "attempts").items() if any(".sim" in n for n in m)}
    assert into_sim == {}
