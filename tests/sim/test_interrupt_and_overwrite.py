"""contactguard-sim interrupted at several moments (once, twice, SIGINT, SIGTERM, a hard kill) resumes to the
dataset a fresh run gives; ``overwrite=true`` deletes only what contactguard-sim wrote (issue 13, cases 1, 5)."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from helpers.cli import main_error
from helpers.sim import TINY_PX, assert_same_split, benchmark_flags

from lerobot_contactguard.sim.constants import MANIFEST_FILE
from lerobot_contactguard.sim.episode import EpisodeRunner
from lerobot_contactguard.sim.generate import GenerationConfig, GenerationInterrupted, SplitWriter, generate
from lerobot_contactguard.sim.scene import SceneConfig

SPLITS_USED = ("world_model", "probe_train")


def _config(out: Path, **changes) -> GenerationConfig:
    return GenerationConfig(
        **{
            "output_dir": out,
            "world_model_episodes": 1,
            "probe_train_episodes": 2,
            "probe_val_episodes": 0,
            "probe_test_episodes": 0,
            "workers": 1,
            "scene": SceneConfig(image_height=TINY_PX, image_width=TINY_PX),
            **changes,
        }
    )


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> Path:
    """An uninterrupted run of the same config."""
    out = tmp_path_factory.mktemp("fresh") / "out"
    generate(_config(out))
    return out


def _signal(sig=signal.SIGINT) -> None:
    os.kill(os.getpid(), sig)


def _after(real, when, sig=signal.SIGINT):
    """``real`` that, when ``when(self)`` holds, signals this process right after (or before) running."""

    def wrapped(self, *args, **kwargs):
        result = real(self, *args, **kwargs)
        if when(self):
            _signal(sig)
        return result

    return wrapped


def _before(real, when, sig=signal.SIGINT):
    def wrapped(self, *args, **kwargs):
        if when(self):
            _signal(sig)
        return real(self, *args, **kwargs)

    return wrapped


def _interrupted_run(out: Path, monkeypatch, patch) -> None:
    """One run of the config with ``patch`` applied, which must end in a clean GenerationInterrupted."""
    with monkeypatch.context() as patched:
        patch(patched)
        try:
            with pytest.raises(GenerationInterrupted, match=r"--resume=true"):
                generate(_config(out))
        except KeyboardInterrupt:
            pytest.fail("the interrupt escaped generate() instead of a clean, resumable stop")


def _in_probe_train(writer) -> bool:
    return writer.split == "probe_train"


MOMENTS = {
    # the case: the split folder is created, no episode yet (old code: no attempts file on resume)
    "after_creating_a_split": lambda mp: mp.setattr(
        SplitWriter, "open", _after(SplitWriter.open, _in_probe_train)
    ),
    # between lerobot's save_episode and the attempts file: both or neither must be kept
    "between_episode_and_attempt_row": lambda mp: mp.setattr(
        SplitWriter,
        "_write_attempts",
        _before(SplitWriter._write_attempts, lambda w: w.split == "probe_train" and len(w.rows) == 1),
    ),
    # SIGTERM while an episode is being simulated
    "sigterm_mid_episode": lambda mp: mp.setattr(
        EpisodeRunner,
        "run",
        _before(EpisodeRunner.run, lambda r: _count(r) == 2, signal.SIGTERM),
    ),
    # Ctrl-C twice: the second one while the first is finalising the split
    "twice": lambda mp: (
        mp.setattr(SplitWriter, "write", _after(SplitWriter.write, _in_probe_train)),
        mp.setattr(SplitWriter, "close", _before(SplitWriter.close, _in_probe_train, signal.SIGINT)),
    ),
}


def _count(runner) -> int:
    runner._test_calls = getattr(runner, "_test_calls", 0) + 1
    return runner._test_calls


@pytest.mark.slow
@pytest.mark.parametrize("moment", sorted(MOMENTS))
def test_an_interrupt_at_any_moment_resumes_to_the_fresh_dataset(fresh, tmp_path, monkeypatch, moment):
    out = tmp_path / "out"
    _interrupted_run(out, monkeypatch, MOMENTS[moment])
    generate(_config(out, resume=True))
    for split in SPLITS_USED:
        assert_same_split(fresh, out, split)


@pytest.mark.slow
def test_a_split_a_hard_kill_left_without_its_manifest_is_regenerated(fresh, tmp_path, monkeypatch):
    out = tmp_path / "out"
    _interrupted_run(
        out,
        monkeypatch,
        lambda mp: mp.setattr(SplitWriter, "write", _after(SplitWriter.write, _in_probe_train)),
    )
    (out / "probe_train" / MANIFEST_FILE).unlink()  # what a SIGKILL while the split is open leaves
    generate(_config(out, resume=True))
    for split in SPLITS_USED:
        assert_same_split(fresh, out, split)


def _losing_a_result(real):
    """lerobot's camera encoder thread, except that the first one of probe_train's top camera finishes its
    video but hands back no result: what lerobot's streaming encoder sees of a thread that overran its 120 s
    wait (a stopped run), after its 5 s wait for the result instead."""
    lost = []

    def run(self):
        real(self)
        path = Path(self.video_path)
        if not lost and "probe_train" in path.parts and "images.top" in path.name:
            lost.append(self.result_queue.get())

    return run


@pytest.mark.slow
def test_an_episode_the_video_encoder_lost_stops_its_split_and_resume_regenerates_it(
    fresh, tmp_path, monkeypatch, capsys
):
    from lerobot.datasets.video_utils import _CameraEncoderThread

    from lerobot_contactguard.scripts.contactguard_sim import main

    out = tmp_path / "out"
    episodes = {"world_model": 1, "probe_train": 2, "probe_val": 0, "probe_test": 0}  # as _config
    flags = benchmark_flags(out, report="false", **{f"{split}_episodes": n for split, n in episodes.items()})
    with monkeypatch.context() as patched:
        patched.setattr(_CameraEncoderThread, "run", _losing_a_result(_CameraEncoderThread.run))
        message = main_error(main, flags, capsys, "contactguard-sim")
    assert message.startswith(f"{out / 'probe_train'}: lerobot's video encoder failed on episode 0 (")
    assert "observation.images.top" in message and "--resume=true" in message
    assert (out / "world_model" / MANIFEST_FILE).is_file()  # the finished split is kept
    assert not (out / "probe_train" / MANIFEST_FILE).exists()  # the failed one is not taken for finished
    generate(_config(out, resume=True))
    for split in SPLITS_USED:
        assert_same_split(fresh, out, split)


def test_overwrite_refuses_a_folder_contactguard_sim_did_not_write(tmp_path, capsys):
    from lerobot_contactguard.scripts.contactguard_sim import main

    out = tmp_path / "D"
    (out / "important").mkdir(parents=True)
    (out / "important" / "notes.txt").write_text("x")
    flags = [f"--output_dir={out}", "--overwrite=true", "--world_model_episodes=1", "--workers=1"]
    flags += [
        "--probe_train_episodes=0",
        "--probe_val_episodes=0",
        "--probe_test_episodes=0",
        "--report=false",
    ]
    assert "holds no contactguard-sim output" in main_error(main, flags, capsys, "contactguard-sim")
    assert (out / "important" / "notes.txt").read_text() == "x"
    assert sorted(p.name for p in out.iterdir()) == ["important"]
    err = main_error(main, [*flags[:1], "--resume=true", *flags[2:]], capsys, "contactguard-sim")
    assert "holds no contactguard-sim output" in err


@pytest.mark.slow
def test_overwrite_deletes_only_what_contactguard_sim_wrote(fresh, tmp_path):
    from lerobot_contactguard.scripts.contactguard_sim import SimCommandConfig, run

    out = tmp_path / "out"
    small = {**vars(_config(out, world_model_episodes=1, probe_train_episodes=0)), "report": True}
    run(SimCommandConfig(**small))
    (out / "notes.txt").write_text("mine")
    (out / "mine").mkdir()
    (out / "mine" / "data.csv").write_text("1,2")
    assert json.loads((out / "contactguard_sim.json").read_text())["entries"] == ["report", "world_model"]
    run(SimCommandConfig(**{**small, "probe_train_episodes": 2, "overwrite": True, "report": False}))
    assert (out / "notes.txt").read_text() == "mine" and (out / "mine" / "data.csv").read_text() == "1,2"
    assert sorted(p.name for p in out.iterdir()) == [
        "contactguard_sim.json", "mine", "notes.txt", "probe_train", "world_model",
    ]  # fmt: skip
    for split in SPLITS_USED:
        assert_same_split(fresh, out, split)
