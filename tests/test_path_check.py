"""Do the guard's approximate paths change its verdicts? ``contactguard-bench --only=[agreement]`` on a real
guard directory and a real simulated test split, as a user checks a path before switching it on."""

import json
import shutil
import sys

import numpy as np
import pytest
from helpers.closed_loop_guard import save_guard
from helpers.sim import benchmark_flags

from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.path_check import attempt_inputs, path_agreement
from lerobot_contactguard.scripts import contactguard_bench

pytestmark = pytest.mark.slow
PATHS = [("bf16", "fp32"), ("fp32", "bf16")]


@pytest.fixture(scope="module")
def guard_and_test_split(tmp_path_factory):
    from lerobot_contactguard.scripts.contactguard_sim import main as simulate

    tmp = tmp_path_factory.mktemp("agreement")
    splits = {"world_model_episodes": 0, "probe_train_episodes": 0, "probe_val_episodes": 0}
    simulate(benchmark_flags(tmp / "sim", **splits, probe_test_episodes=2))
    return save_guard(tmp / "guard", tau=0.5), tmp / "sim" / "probe_test"


def _p_fail(guard_dir, data, encode_path: str = "fp32") -> np.ndarray:
    """P(fail) of every attempt through a guard on ``encode_path``, one observe/check sequence per attempt."""
    guard = ContactGuard.from_pretrained(guard_dir, encode_path=encode_path)
    out = []
    for observations, chunk in attempt_inputs(guard, data):
        guard.reset()
        for observation in observations:
            guard.observe(observation)
        out.append(guard.check(chunk).p_fail)
    return np.array(out)


def test_the_bench_row_of_each_path_against_the_exact_guard(guard_and_test_split, tmp_path, monkeypatch):
    guard_dir, data = guard_and_test_split
    output = tmp_path / "agreement.json"
    flags = [f"--output={output}", "--only=[agreement]", f"--agreement_guard={guard_dir}"]
    flags += [f"--agreement_data={data}", "--agreement_paths=[[bf16,fp32],[fp32,bf16]]"]
    monkeypatch.setattr(sys, "argv", ["contactguard-bench", *flags])
    contactguard_bench.main()
    rows = json.loads(output.read_text())["rows"]
    assert [(r["encode_path"], r["rollout_path"]) for r in rows] == [("fp32", "fp32"), *PATHS]
    exact = _p_fail(guard_dir, data)
    assert len(exact) >= 2 and np.isfinite(exact).all()  # every test episode has a scored attempt
    for row in rows:
        assert row["attempts"] == row["scored"] == len(exact) and row["fail_safe"] == 0
    assert rows[0]["p_fail_change_max"] == 0 and rows[0]["verdict_flips"] == 0
    for row in rows[1:]:  # bf16 is approximate: a real, small change of P(fail)
        assert row["active"] == f"{row['encode_path']}/{row['rollout_path']}"
        assert 0 < row["p_fail_change_max"] < 0.1 and row["p_fail_change_mean"] <= row["p_fail_change_max"]


def test_a_threshold_between_the_exact_and_the_approximate_score_is_a_flip(guard_and_test_split, tmp_path):
    guard_dir, data = guard_and_test_split
    exact, approx = _p_fail(guard_dir, data), _p_fail(guard_dir, data, encode_path="bf16")
    assert exact[0] != approx[0]
    tau = float(exact[0] + approx[0]) / 2  # the first attempt's verdict differs between the two paths
    moved = save_guard(tmp_path / "tight", tau=tau)
    rows = path_agreement(moved, data, [("bf16", "fp32")])
    assert rows[1]["tau"] == pytest.approx(tau)
    assert rows[1]["verdict_flips"] == int(np.sum((exact > tau) != (approx > tau))) >= 1
    assert rows[1]["p_fail_change_max"] == pytest.approx(np.abs(exact - approx).max(), abs=1e-6)


def test_every_path_runs_the_guard_as_saved(guard_and_test_split, tmp_path):
    """A guard.json action range that no recorded chunk fits: every path, not only the exact one, fails safe."""
    guard_dir, data = guard_and_test_split
    narrow = tmp_path / "narrow"
    shutil.copytree(guard_dir, narrow)
    info = json.loads((narrow / "guard.json").read_text())
    n_actions = len(info["action_names"])
    info["action_range"] = {"min": [-1e-3] * n_actions, "max": [1e-3] * n_actions}
    (narrow / "guard.json").write_text(json.dumps(info))
    rows = path_agreement(narrow, data, PATHS)
    assert [r["fail_safe"] for r in rows] == [rows[0]["attempts"]] * 3 and rows[0]["attempts"] >= 2
    assert all(r["scored"] == 0 for r in rows)
