"""contactguard-compose and lerobot-eval --policy.path=<composed dir>, as subprocesses, on a tiny real ACT and a
tiny real guard (gym-aloha's transfer-cube task, top camera, the ALOHA joint names)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from guarded.builders import GUARD_TIMING, TOP, make_robot_dataset, save_base_policy, tiny_act
from helpers.tiny_guard import tiny_guard, tiny_world_model

from lerobot_contactguard.guarded import GuardedPolicy
from lerobot_contactguard.guarded.modeling_contactguard_guarded import compose_guarded
from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.robots.trigger import GripperTrigger

ALOHA_NAMES = list(JOINT_NAMES)
BIN = Path(sys.executable).parent
ENV = os.environ | {
    "HF_HUB_OFFLINE": "1",
    "OMP_NUM_THREADS": "1",
    "MUJOCO_GL": "egl",
    "PYTHONUNBUFFERED": "1",
}


def cli(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(BIN / args[0]), *args[1:]], capture_output=True, text=True, env=ENV, timeout=timeout, check=False
    )


@pytest.fixture(scope="module")
def parts(tmp_path_factory, one_torch_thread):
    """A saved ACT (ALOHA names, 'top' camera) and two saved guards: one judging its actions with the top
    camera (probe: always fail), one needing a wrist camera the ACT does not have."""
    root = tmp_path_factory.mktemp("compose")
    dataset = make_robot_dataset(
        root / "ds", ALOHA_NAMES, {"top": (48, 64)}, n_frames=20, fps=50, gripper_open=1.0, joint_step=0.01
    )
    act = tiny_act(dataset, chunk_size=20, n_action_steps=20)
    base = save_base_policy(act, root / "base")
    (base / "train_config.json").write_text(json.dumps({"dataset": {"root": str(dataset.root)}}))
    trigger = GripperTrigger.from_preset("aloha_sim", ALOHA_NAMES)
    stats = dataset.meta.stats
    timing = GUARD_TIMING | {"fps": 50}
    world_model = tiny_world_model(cameras=[TOP], action_names=ALOHA_NAMES, stats=stats)
    tiny_guard(world_model, "fail", trigger, save_to=root / "guard", **timing)
    cameras = [TOP, "observation.images.left_wrist"]
    world_model = tiny_world_model(cameras=cameras, action_names=ALOHA_NAMES, stats=stats)
    wrist = tiny_guard(world_model, "fail", trigger, **timing)
    return {
        "root": root,
        "base": base,
        "guard": root / "guard",
        "wrist_guard": wrist.save_pretrained(root / "wrist"),
    }


@pytest.fixture(scope="module")
def composed(parts):
    """contactguard-compose run once as a user runs it: hold 6 ticks after a veto, then re-plan."""
    out = parts["root"] / "guarded"
    done = cli(
        "contactguard-compose", f"--base_policy.path={parts['base']}", f"--guard.path={parts['guard']}",
        f"--output_dir={out}", "--abort=hold", "--hold_steps=6",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


def test_compose_writes_a_directory_lerobot_loads(parts, composed):
    for name in ("config.json", "policy_preprocessor.json", "policy_postprocessor.json", "base_policy/config.json",
                 "base_policy/model.safetensors", "guard/guard.json", "guard/world_model/model.safetensors"):  # fmt: skip
        assert (composed / name).is_file(), name
    config = json.loads((composed / "config.json").read_text())
    base_config = json.loads((parts["base"] / "config.json").read_text())
    assert (
        config["type"] == "contactguard_guarded" and config["abort"] == "hold" and config["hold_steps"] == 6
    )
    assert config["input_features"] == base_config["input_features"]
    assert config["action_feature_names"] == ALOHA_NAMES  # from the base policy's training dataset
    policy = GuardedPolicy.from_pretrained(composed)  # what lerobot's make_policy calls (strict base load)
    assert policy.base.config.type == "act" and policy.action_names == ALOHA_NAMES
    assert json.loads((composed / "base_policy" / "config.json").read_text())["type"] == "act"


def test_compose_refuses_an_existing_directory_and_a_guard_the_policy_cannot_feed(parts, composed):
    with pytest.raises(FileExistsError, match="exists"):
        compose_guarded(parts["base"], parts["guard"], composed)
    bad = parts["root"] / "bad"
    with pytest.raises(ValueError, match=r"lacks camera\(s\) \['observation.images.left_wrist'\]"):
        compose_guarded(parts["base"], parts["wrist_guard"], bad)
    assert not bad.exists()
    with pytest.raises(ValueError, match=r"The base policy has 14 action values .*, the 'so101' preset 6"):
        compose_guarded(
            parts["base"], parts["guard"], bad, robot_preset="so101"
        )  # an ALOHA policy, not an SO arm
    assert not bad.exists()
    policy = compose_guarded(parts["base"], parts["guard"], bad, abort="pause_resume", pause_s=0.5)
    assert policy.pause_ticks == 25  # 0.5 s at the guard's 50 fps
    assert GuardedPolicy.from_pretrained(bad).config.abort == "pause_resume"


def run_lerobot_eval(composed: Path, eval_dir: Path, n_episodes: int, *env_flags: str):
    """lerobot-eval on the composed directory -> (stderr, eval_info, decision records, summary records)."""
    log = eval_dir / "contactguard_decisions.jsonl"
    done = cli(
        "lerobot-eval", f"--policy.path={composed}", *env_flags, f"--eval.n_episodes={n_episodes}",
        "--eval.batch_size=1", "--policy.device=cpu", f"--policy.decision_log={log}", f"--output_dir={eval_dir}",
        timeout=480,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-4000:]
    info = json.loads((eval_dir / "eval_info.json").read_text())
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    return (
        done.stderr,
        info,
        [r for r in lines if r["record"] == "decision"],
        [r for r in lines if r["record"] == "summary"],
    )


@pytest.mark.slow
def test_lerobot_eval_runs_the_composed_guarded_act(parts, composed):
    stderr, info, decisions, summary = run_lerobot_eval(
        composed, parts["root"] / "eval", 2, "--env.type=aloha", "--env.task=AlohaTransferCube-v0",
        "--env.episode_length=12",
    )  # fmt: skip
    assert info["overall"]["n_episodes"] == 2
    assert decisions and {r["verdict"] for r in decisions} == {"abort"}  # the always-fail probe vetoes
    assert {r["outcome"] for r in decisions} == {"hold"}
    assert summary and summary[-1]["decisions"] == len(decisions)
    assert "ContactGuard summary:" in stderr and f"{len(decisions)} decisions" in stderr


@pytest.mark.slow
def test_lerobot_eval_runs_the_composed_guarded_act_on_the_benchmark_env(parts, composed):
    """The same directory on the benchmark's own env (`contactguard_aloha`: three cameras, 25 Hz, outcome-judged
    success); the ACT reads the top view, the guard its top view too."""
    _, info, decisions, summary = run_lerobot_eval(
        composed, parts["root"] / "eval_benchmark", 1, "--env.type=contactguard_aloha", "--env.episode_length=30",
        "--env.scene.image_height=48", "--env.scene.image_width=64",
    )  # fmt: skip
    assert info["overall"]["n_episodes"] == 1
    assert decisions and {r["verdict"] for r in decisions} == {"abort"}
    assert summary and summary[-1]["decisions"] == len(decisions)


# ----- bad input: one line and exit code 2, nothing written (issue 13, cases 10 and 14) ----------------------
def test_a_world_model_or_a_guarded_policy_is_not_a_base_policy(parts, composed, capsys):
    from helpers.cli import main_error

    from lerobot_contactguard.scripts.contactguard_compose import main

    for base, what in [
        (parts["guard"] / "world_model", "a ContactGuard world model"),
        (composed, "already a guarded"),
    ]:
        out = parts["root"] / f"never_{base.name}"
        argv = [f"--base_policy.path={base}", f"--guard.path={parts['guard']}", f"--output_dir={out}"]
        assert what in main_error(main, argv, capsys, "contactguard-compose")
        assert not out.exists()


def test_an_fps_other_than_the_guards_and_an_existing_output_are_one_line(parts, composed, capsys):
    from helpers.cli import main_error

    from lerobot_contactguard.scripts.contactguard_compose import main

    out = parts["root"] / "never_fps"
    argv = [f"--base_policy.path={parts['base']}", f"--guard.path={parts['guard']}", f"--output_dir={out}"]
    assert "--fps=30 differs from the guard's 50 fps" in main_error(
        main, [*argv, "--fps=30"], capsys, "contactguard-compose"
    )
    assert not out.exists()
    argv[-1] = f"--output_dir={composed}"
    assert "exists; compose writes a new directory" in main_error(main, argv, capsys, "contactguard-compose")


@pytest.mark.slow
def test_a_guard_the_policy_cannot_feed_is_one_line_from_the_command(parts):
    from helpers.cli import command_error

    out = parts["root"] / "never_wrist"
    done = cli(
        "contactguard-compose", f"--base_policy.path={parts['base']}", f"--guard.path={parts['wrist_guard']}",
        f"--output_dir={out}",
    )  # fmt: skip
    assert "lacks camera(s) ['observation.images.left_wrist']" in command_error(done, "contactguard-compose")
    assert not out.exists()
