"""``contactguard-bench`` through its CLI with a tiny model: every benchmark writes its rows, all positive.

No timing assertions: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers.cli import main_error

from lerobot_contactguard.scripts import contactguard_bench

TINY_TRAIN_CONFIG = {
    "dataset": {"repo_id": "local/contactguard_sim", "root": None},
    "policy": {
        "type": "contactguard_wm",
        "device": "cpu",
        "n_context": 3,
        "n_targets": 2,
        "latent_dim": 16,
        "image_size": 32,
        "encoder_kwargs": {"patch_size": 8, "depth": 1, "embed_dim": 32, "num_heads": 2},
        "depth": 2,
        "heads": 2,
        "head_dim": 8,
        "ffn_dim": 32,
        "head_hidden_mult": 2,
        "sigreg_directions": 8,
        "push_to_hub": False,
    },
    "batch_size": 2,
    "steps": 1,
    "wandb": {"enable": False},
}
HORIZONS = [2, 5]


def _run_cli(capsys, args: list[str]) -> str:
    contactguard_bench.main(args)
    return capsys.readouterr().out


def _positive(row: dict, keys: list[str]) -> None:
    for key in keys:
        assert isinstance(row[key], int | float) and row[key] > 0, (key, row)


def test_tiny_bench_writes_every_row_with_positive_numbers(tmp_path: Path, capsys):
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps(TINY_TRAIN_CONFIG))
    output = tmp_path / "bench" / "tiny.json"
    stdout = _run_cli(
        capsys,
        [
            f"--output={output}",
            f"--train_configs={{tiny: {config}}}",
            f"--rollout_config={config}",
            "--only=[train,rollout,guard]",
            f"--horizons={HORIZONS}".replace(" ", ""),
            "--rollout_image_size=32",
            "--camera_size=32",
            "--train_steps=1",
            "--repeats=1",
            "--threads=1",
            "--guard_horizon=6",
            "--guard_k_pre=4",
            "--rollout_modes=[eager,rollout,rollout_bf16]",  # compiled: a minute of C++ compilation
            "--guard_paths=[[fp32,fp32],[int8,bf16]]",
            "--guard_ticks=3",
        ],
    )
    result = json.loads(output.read_text())
    rows = result["rows"]
    assert result["machine"]["threads"] == 1
    assert len(result["machine"]["load_average_before"]) == 3

    train = [row for row in rows if row["benchmark"] == "train"]
    assert [row["config"] for row in train] == ["tiny"]
    _positive(train[0], ["batch_size", "step_ms", "windows_per_s", "frames_per_s"])

    rollout = [row for row in rows if row["benchmark"] == "rollout"]
    modes = ["eager", "rollout", "rollout_bf16"]
    assert [(row["mode"], row["K"]) for row in rollout] == [(m, k) for m in modes for k in HORIZONS]
    for row in rollout:
        _positive(row, ["encode_ms", "rollout_ms", "total_ms"])
        assert row["exact"] == (row["dtype"] == "float32")

    for row in rollout:
        _positive(row, ["cpu_ms", "x_vs_eager", "weight_GB_s", "GFLOP_s"])
    encode = [row for row in rows if row["benchmark"] == "encode"]
    assert [row["path"] for row in encode] == ["fp32", "bf16", "int8"]
    for row in encode:
        _positive(row, ["encode_ms", "x_vs_fp32", "GFLOP_s"])

    guard = [row for row in rows if row["benchmark"] == "guard"]
    assert [(row["encode_path"], row["rollout_path"]) for row in guard] == [
        ("fp32", "fp32"),
        ("int8", "bf16"),
    ]
    for row in guard:
        assert row["K"] == 6 and row["views"] == 3 and 0 <= row["ticks_in_period"] <= 1
        _positive(row, ["encode_ms", "decision_ms", "total_ms", "tick_ms_median"])
    assert guard[0]["p_fail_change"] == 0

    assert not [row for row in rows if row["benchmark"] == "sim"]  # not selected
    for kind in ("train", "rollout", "guard"):
        assert kind in stdout  # the table names every benchmark that ran


def test_sim_benchmark_row(tmp_path: Path, capsys):
    pytest.importorskip("mujoco")
    output = tmp_path / "sim.json"
    _run_cli(
        capsys,
        [f"--output={output}", "--only=[sim]", "--sim_episodes=1", "--sim_workers=1", "--sim_image_size=32"],
    )
    (row,) = json.loads(output.read_text())["rows"]
    assert row["benchmark"] == "sim"
    _positive(row, ["frames", "seconds", "frames_per_s", "episodes_per_s"])


def test_unknown_benchmark_name_is_rejected(capsys):
    message = main_error(contactguard_bench.main, ["--only=[rollout,warp]"], capsys, "contactguard-bench")
    assert message.startswith("`only`: unknown benchmark(s) ['warp']")


def test_threshold_rows_show_the_bagged_tau_closer_to_the_best_one(tmp_path: Path, capsys):
    """On 40-attempt splits of scores whose best tau is known, the median of Youden's taus on resamples
    moves less between splits and loses less of the best TPR - FPR than Youden's J on the split itself."""
    output = tmp_path / "threshold.json"
    stdout = _run_cli(
        capsys,
        [
            f"--output={output}",
            "--only=[threshold]",
            "--threshold_draws=60",
            "--threshold_separations=[1.0]",
            "--threshold_val_sizes=[40]",
            "--threshold_resamples=100",
        ],
    )
    point, bagged = json.loads(output.read_text())["rows"]
    assert (point["rule"], bagged["rule"]) == ("point", "bagged (100)")
    assert point["optimal_J"] == bagged["optimal_J"] == pytest.approx(0.383, abs=1e-3)  # 2 Phi(1/2) - 1
    assert bagged["sd_logit_tau"] < point["sd_logit_tau"]
    assert point["mean_J"] < bagged["mean_J"] < bagged["optimal_J"]
    assert "bagged (100)" in stdout


def test_threshold_sizes_without_both_classes_are_rejected(capsys):
    message = main_error(
        contactguard_bench.main,
        ["--only=[threshold]", "--threshold_val_sizes=[3]"],
        capsys,
        "contactguard-bench",
    )
    assert "threshold_val_sizes" in message and "[3]" in message
