"""Generated datasets, read back through lerobot's LeRobotDataset: schema, labels, determinism, resume."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
import torch
from helpers.sim import BENCHMARK_EPISODES, BENCHMARK_SEED, TINY_PX, assert_same_split, load_split

from lerobot_contactguard.robots.aloha_sim import GRIPPER_ACTION_INDICES, GRIPPER_CLOSE_THRESHOLD, JOINT_NAMES
from lerobot_contactguard.sim.constants import BENCHMARK_REVISION, CAMERA_NAMES, FAILURE_KINDS, MANIFEST_FILE
from lerobot_contactguard.sim.generate import (
    SPLITS,
    GenerationConfig,
    GenerationInterrupted,
    SplitWriter,
    generate,
)
from lerobot_contactguard.sim.perturbations import Perturbation
from lerobot_contactguard.sim.report import read_attempts
from lerobot_contactguard.sim.scene import SceneConfig


def _episode_columns(dataset, key: str) -> list[torch.Tensor]:
    """Per-episode stacked values of one non-image column: list of (T, ...) tensors."""
    column = torch.stack(list(dataset.hf_dataset[key]))
    episodes = torch.tensor(dataset.hf_dataset["episode_index"])
    return [column[episodes == e] for e in range(dataset.num_episodes)]


@pytest.mark.slow
@pytest.mark.parametrize("split", SPLITS)
def test_split_schema_and_frames(benchmark_root: Path, split: str):
    dataset = load_split(benchmark_root, split)
    assert dataset.fps == 25
    assert dataset.num_episodes == BENCHMARK_EPISODES[split]
    assert dataset.meta.robot_type == "contactguard_aloha_sim"
    features = dataset.meta.features
    for cam in CAMERA_NAMES:
        assert features[f"observation.images.{cam}"]["dtype"] == "video"  # the default, as lerobot-record's
        assert tuple(features[f"observation.images.{cam}"]["shape"]) == (TINY_PX, TINY_PX, 3)
    for key in ("observation.state", "action"):
        assert features[key]["names"] == list(JOINT_NAMES)
        assert tuple(features[key]["shape"]) == (14,)
    item = dataset[len(dataset) // 2]
    for cam in CAMERA_NAMES:
        image = item[f"observation.images.{cam}"]
        assert image.shape == (3, TINY_PX, TINY_PX)
        assert 0.0 <= image.min() < image.max() <= 1.0
    assert item["observation.state"].shape == (14,)
    assert item["action"].shape == (14,)
    timestamps = _episode_columns(dataset, "timestamp")[0]  # (T,) s
    assert torch.allclose(timestamps[1] - timestamps[0], torch.tensor(1 / 25))


@pytest.mark.slow
@pytest.mark.parametrize("split", SPLITS)
def test_labels_and_attempt_metadata(benchmark_root: Path, split: str):
    dataset = load_split(benchmark_root, split)
    rows = read_attempts(benchmark_root / split)
    assert [r["episode_index"] for r in rows] == list(range(dataset.num_episodes))
    actions = _episode_columns(dataset, "action")
    success = _episode_columns(dataset, "episode_success")
    for row, action, ok in zip(rows, actions, success, strict=True):
        closed = action[:, list(GRIPPER_ACTION_INDICES)] < GRIPPER_CLOSE_THRESHOLD  # (T, 2)
        crossing = (closed[1:] & ~closed[:-1]).any(dim=1)  # (T - 1,) open -> closed between frames
        assert not closed[0].any()  # both grippers start open
        assert row["closure_frame"] == int(torch.nonzero(crossing)[0]) + 1  # first crossing, stored actions
        assert row["attempt_index"] == 0
        assert torch.all(ok == 1 - row["label"])  # per-frame flag agrees with the attempt label
        assert (row["failure_kind"] is None) == (row["label"] == 0)
        assert row["failure_kind"] is None or row["failure_kind"] in FAILURE_KINDS
        assert Perturbation.from_dict(row["perturbation"]).to_dict() == row["perturbation"]
        assert row["closure_frame"] >= 15 and len(action) - row["closure_frame"] >= 25


@pytest.mark.slow
def test_both_outcomes_and_disjoint_seeds(benchmark_root: Path):
    rows = {split: read_attempts(benchmark_root / split) for split in SPLITS}
    labels = {r["label"] for split_rows in rows.values() for r in split_rows}
    assert labels == {0, 1}
    seeds = [{r["seed"] for r in split_rows} for split_rows in rows.values()]
    assert sum(len(s) for s in seeds) == len(set().union(*seeds))


def _small_config(output_dir: Path, workers: int, seed: int = BENCHMARK_SEED) -> GenerationConfig:
    return GenerationConfig(
        output_dir=output_dir,
        world_model_episodes=BENCHMARK_EPISODES["world_model"],
        probe_train_episodes=0,
        probe_val_episodes=0,
        probe_test_episodes=0,
        seed=seed,
        workers=workers,
        scene=SceneConfig(image_height=TINY_PX, image_width=TINY_PX),
    )


def _assert_same_split(root_a: Path, root_b: Path):
    assert_same_split(root_a, root_b, "world_model")


@pytest.mark.slow
def test_same_seed_same_dataset_with_two_workers(benchmark_root: Path, tmp_path: Path):
    """Two worker processes reproduce the single-process fixture exactly."""
    generate(_small_config(tmp_path / "two_workers", workers=2))
    _assert_same_split(benchmark_root, tmp_path / "two_workers")


def _decoded_frames(path: Path) -> int:
    import av

    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


@pytest.mark.slow
def test_video_holds_the_image_runs_frames_and_resumes_only_with_its_codec(
    tmp_path: Path, capfd: pytest.CaptureFixture
):
    """video (the default) writes the same episodes as video=false does as PNGs, as MP4 (h264 at CRF 18) within a
    few levels of the PNG frames, without FFmpeg's per-episode encoder banner on stderr."""
    generate(GenerationConfig(**{**vars(_small_config(tmp_path / "images", workers=1)), "video": False}))
    video = vars(_small_config(tmp_path / "video", workers=1))
    capfd.readouterr()
    generate(GenerationConfig(**video))
    assert "libx264" not in capfd.readouterr().err
    images, videos = (
        load_split(tmp_path / "images", "world_model"),
        load_split(tmp_path / "video", "world_model"),
    )
    for key in ("action", "observation.state", "episode_success"):
        assert torch.equal(
            torch.stack(list(images.hf_dataset[key])), torch.stack(list(videos.hf_dataset[key]))
        )
    info = videos.meta.features[f"observation.images.{CAMERA_NAMES[0]}"]
    assert (info["dtype"], info["info"]["video.codec"], info["info"]["video.crf"]) == ("video", "h264", 18)
    for cam in CAMERA_NAMES:  # every recorded frame is in the video: none dropped by the encoder's queue
        files = sorted(
            (tmp_path / "video" / "world_model" / "videos" / f"observation.images.{cam}").rglob("*.mp4")
        )
        assert sum(_decoded_frames(f) for f in files) == len(videos), cam
    assert images.meta.features[f"observation.images.{CAMERA_NAMES[0]}"]["dtype"] == "image"
    for idx in (1, len(images) // 2, len(images) - 1):
        for cam in CAMERA_NAMES:
            key = f"observation.images.{cam}"
            error = [
                (images[i][key] - videos[idx][key]).abs().mean().item() for i in (idx - 1, idx)
            ]  # [0, 1]
            assert error[1] < 8 / 255, (idx, cam, error)  # 32 px frames; about 1 level at the demo's 96 px
            if idx == 1:  # the arm moves between frames 0 and 1: the video's frame 1 is the image run's
                assert error[1] < error[0], (cam, error)
    with pytest.raises(ValueError, match="different config"):
        generate(GenerationConfig(**{**video, "video_codec": "libsvtav1", "resume": True}))


def _decoded_videos(root: Path) -> dict[str, list]:
    """Every MP4 under ``root`` (relative path) -> its decoded frames, (H, W, 3) uint8 arrays."""
    import av

    decoded = {}
    for path in sorted(root.rglob("*.mp4")):
        with av.open(str(path)) as container:
            decoded[str(path.relative_to(root))] = [
                f.to_ndarray(format="rgb24") for f in container.decode(video=0)
            ]
    return decoded


@pytest.mark.slow
def test_a_seeds_video_repeats_frame_for_frame(tmp_path: Path):
    """Two runs of one seed at the demo's 96 px write the same video, every frame of every camera. With x264's
    default macroblock-tree rate control, frames 2-3 of some episodes differed from run to run (docs/results.md,
    "Run to run"), and so did the world models trained on them."""
    runs = []
    for run in ("a", "b"):
        config = vars(_small_config(tmp_path / run, workers=2))
        generate(GenerationConfig(**{**config, "world_model_episodes": 8, "scene": SceneConfig()}))
        runs.append(_decoded_videos(tmp_path / run))
    assert sorted(runs[0]) == sorted(runs[1]) and len(runs[0]) == len(CAMERA_NAMES)
    for name, frames in runs[0].items():
        assert len(frames) == len(runs[1][name]) > 8 * 50, name
        differing = [
            i for i, (a, b) in enumerate(zip(frames, runs[1][name], strict=True)) if not (a == b).all()
        ]
        assert not differing, (name, differing)


def test_refuses_to_overwrite_existing_output(benchmark_root: Path):
    info = benchmark_root / "world_model" / "meta" / "info.json"
    before = (info.stat().st_mtime_ns, info.read_bytes())
    with pytest.raises(FileExistsError, match=r"already exists.*refusing to overwrite"):
        generate(_small_config(benchmark_root, workers=1))
    assert (info.stat().st_mtime_ns, info.read_bytes()) == before


@pytest.mark.slow
def test_interrupt_keeps_finished_episodes_and_resume_completes(
    benchmark_root: Path, tmp_path: Path, monkeypatch
):
    """A SIGTERM after the first episode stops cleanly; resume yields the uninterrupted dataset."""
    real_write = SplitWriter.write

    def write_then_terminate(self, record):
        real_write(self, record)
        os.kill(os.getpid(), signal.SIGTERM)

    out = tmp_path / "interrupted"
    monkeypatch.setattr(SplitWriter, "write", write_then_terminate)
    with pytest.raises(GenerationInterrupted, match=r"after 1/2 episodes.*--resume=true"):
        generate(_small_config(out, workers=1))
    monkeypatch.setattr(SplitWriter, "write", real_write)
    assert load_split(out, "world_model").num_episodes == 1

    with pytest.raises(FileExistsError):
        generate(_small_config(out, workers=1))
    with pytest.raises(ValueError, match="different config"):
        generate(GenerationConfig(**{**vars(_small_config(out, 1, seed=7)), "resume": True}))
    manifest = out / "world_model" / MANIFEST_FILE  # as an older revision wrote it: no revision key
    written = manifest.read_text()
    older = json.loads(written)
    del older["content"]["revision"]
    manifest.write_text(json.dumps(older))
    with pytest.raises(
        ValueError, match=f"generated with benchmark revision 1, this is revision {BENCHMARK_REVISION}"
    ):
        generate(GenerationConfig(**{**vars(_small_config(out, workers=1)), "resume": True}))
    manifest.write_text(written)
    generate(GenerationConfig(**{**vars(_small_config(out, workers=1)), "resume": True}))
    _assert_same_split(benchmark_root, out)


def test_episode_seeds_differ_by_split_and_index():
    from lerobot_contactguard.sim.generate import episode_seed

    seeds = [episode_seed(0, split, i) for split in SPLITS for i in range(50)]
    assert len(set(seeds)) == len(seeds)
    assert episode_seed(0, "probe_val", 3) == episode_seed(0, "probe_val", 3)
    assert episode_seed(1, "probe_val", 3) != episode_seed(0, "probe_val", 3)


def test_generation_config_rejects_bad_values(tmp_path: Path):
    with pytest.raises(ValueError, match="probe_val_episodes=-1"):
        GenerationConfig(output_dir=tmp_path, probe_val_episodes=-1)
    with pytest.raises(ValueError, match="workers=0"):
        GenerationConfig(output_dir=tmp_path, workers=0)
    with pytest.raises(ValueError, match=r"video_codec='av1' is not one of \('h264', 'hevc', 'libsvtav1'\)"):
        GenerationConfig(output_dir=tmp_path, video_codec="av1")
    with pytest.raises(ValueError, match="video_crf=60 is out of range"):
        GenerationConfig(output_dir=tmp_path, video_crf=60)
    with pytest.raises(ValueError, match="contradict"):
        GenerationConfig(output_dir=tmp_path, overwrite=True, resume=True)
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        generate(GenerationConfig(output_dir=tmp_path / "missing", resume=True))


@pytest.mark.slow
def test_resume_with_more_episodes_appends_the_next_seeded_ones(benchmark_root: Path, tmp_path: Path):
    """Growing a finished split by resume gives the dataset a fresh run of the larger size gives, and
    contactguard-sim's speed counts only the frames it wrote."""
    from lerobot_contactguard.scripts.contactguard_sim import SimCommandConfig, run

    out = tmp_path / "grown"
    small = {**vars(_small_config(out, workers=1)), "world_model_episodes": 1, "report": False}
    run(SimCommandConfig(**small))
    assert not (out / "probe_train").exists()  # a split of 0 episodes gets no folder
    one = load_split(out, "world_model").meta.total_frames
    report = run(SimCommandConfig(**{**small, "world_model_episodes": 2, "resume": True, "report": True}))
    _assert_same_split(benchmark_root, out)
    assert report["frames"] == load_split(out, "world_model").meta.total_frames
    assert report["frames_generated"] == report["frames"] - one > 0
