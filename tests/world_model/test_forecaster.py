"""The forecaster: its chunk summary, anchored windows, the closed-form fits (kernel and linear), and its
refusals."""

import pytest
import torch

from lerobot_contactguard.world_model.forecaster import (
    PLAN_ALPHAS,
    ForecasterConfig,
    LatentForecaster,
    anchor_rows,
    chunk_summary,
    fit_forecaster,
)
from lerobot_contactguard.world_model.latent_training import EpisodeLatents

D, A, K, T = 4, 3, 6, 40
CLOSURE = 20


def test_chunk_summary_is_the_mean_step_magnitude_and_the_mean_action():
    actions = torch.tensor([[[0.0, 1.0], [2.0, 1.0], [1.0, 4.0]]])  # (1, K=3, A=2)
    summary = chunk_summary(actions)
    # steps: |2-0|, |1-2| -> 1.5 ; |1-1|, |4-1| -> 1.5 ; means 1.0 and 2.0
    assert torch.allclose(summary, torch.tensor([[1.5, 1.5, 1.0, 2.0]]))
    with pytest.raises(ValueError, match=r"\(B, K, A\) with K >= 2"):
        chunk_summary(actions[:, :1])


def test_chunk_summary_with_segments_gives_the_mean_action_of_each_part():
    actions = torch.arange(5.0).reshape(1, 5, 1)  # (1, K=5, A=1): 0, 1, 2, 3, 4
    # steps all 1; parts [0, 1, 2] and [3, 4] (torch.tensor_split's, the first the longer) -> 1.0, 3.5
    assert torch.equal(chunk_summary(actions, segments=2), torch.tensor([[1.0, 1.0, 3.5]]))
    assert torch.equal(chunk_summary(actions, segments=1), chunk_summary(actions))
    with pytest.raises(ValueError, match=r"K >= segments=6, got \(1, 5, 1\)"):
        chunk_summary(actions, segments=6)


def _order_episodes(n: int, seed: int = 0) -> tuple[EpisodeLatents, dict[int, list[int]]]:
    """Episodes whose chunk visits +v then -v on action 0 (or -v then +v), switching half-way through the
    chunk, where v is random: the whole chunk's mean and step size are the same for both orders, but the
    latent K frames after the anchor follows where the plan ends."""

    def draw(ep: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        value = (0.5 + torch.rand(1, generator=g).item()) * (1 if ep % 2 else -1)
        a = torch.randn(T, A, generator=g) * 0.01  # (T, A)
        anchor = CLOSURE - 2
        a[anchor : anchor + K // 2, 0] += value
        a[anchor + K // 2 : anchor + K, 0] -= value
        z = torch.randn(T, D, generator=g) * 0.1
        z[anchor + K :, 0] -= 3.0 * value  # the state the plan ends in
        return z, a

    return _episodes(n, seed, draw)


def test_two_segments_read_where_the_chunk_ends_which_its_mean_does_not():
    cache, closures = _order_episodes(60)
    cfg = ForecasterConfig(fit=True, k_pre=2, jitter=0, folds=3)
    rows = anchor_rows(cache.episode, closures, cfg.k_pre, cfg.jitter, 1, K)
    parts, whole = LatentForecaster(D, A, K, segments=2), LatentForecaster(D, A, K)
    fit_forecaster(parts, cache, rows, ForecasterConfig(fit=True, k_pre=2, jitter=0, folds=3, segments=2))
    fit_forecaster(whole, cache, rows, cfg)
    assert parts.weight.shape == (D, D + 3 * A) and parts.summary_high.shape == (3 * A,)

    new, new_closures = _order_episodes(20, seed=1)
    test_rows = anchor_rows(new.episode, new_closures, cfg.k_pre, cfg.jitter, 1, K)
    chunks = new.actions[test_rows[:, None] + torch.arange(K)]  # (M, K, A)
    end = new.latents[test_rows + K, 0]  # (M,)

    def error(f: LatentForecaster) -> float:  # MSE of the end-state dimension
        return float(((f(new.latents[test_rows], chunks)[:, 0] - end) ** 2).mean())

    spread = float(((end - end.mean()) ** 2).mean())
    assert error(whole) > 0.7 * spread  # the mean of +v then -v is 0 either way
    assert error(parts) < 0.1 * spread
    with pytest.raises(
        ValueError, match=r"segments must be an integer in 1..6 \(parts of its 6-step chunk\), got 7"
    ):
        LatentForecaster(D, A, K, segments=7)


def test_anchor_rows_keep_windows_inside_their_episode():
    episode = torch.tensor([0] * 10 + [5] * 12)  # two episodes, ids 0 and 5
    closures = {0: [6], 5: [4, 11], 9: [3]}  # episode 9 is not in this cache
    rows = anchor_rows(episode, closures, k_pre=2, jitter=1, n_context=2, horizon=3)
    # ep 0: anchors 3..5, each needs anchor+3 < 10 -> rows 3, 4, 5
    # ep 5 (rows 10..21): closure 4 -> anchors 1..3 (anchor >= C-1 = 1); closure 11 -> 8..10, need +3 < 12 -> 8
    assert rows.tolist() == [3, 4, 5, 11, 12, 13, 18]


def _episodes(n: int, seed: int, draw) -> tuple[EpisodeLatents, dict[int, list[int]]]:
    """A cache of n episodes of T frames, each closing at CLOSURE; ``draw(ep, g)`` gives its (T, D) latents
    and (T, A) actions from the generator g."""
    g = torch.Generator().manual_seed(seed)
    latents, actions = zip(*(draw(ep, g) for ep in range(n)), strict=True)
    episode = torch.arange(n).repeat_interleave(T)  # (n T,)
    return EpisodeLatents(torch.cat(latents), torch.cat(actions), episode), {ep: [CLOSURE] for ep in range(n)}


def _shaky_episodes(n: int, seed: int = 0) -> tuple[EpisodeLatents, dict[int, list[int]]]:
    """Episodes whose chunk noise level decides the latent K frames after the anchor; z_t does not show it."""

    def draw(ep: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        level = 0.1 + torch.rand(1, generator=g).item()
        a = torch.randn(T, A, generator=g) * level  # (T, A) zero-mean: the mean action says nothing
        z = torch.randn(T, D, generator=g) * 0.1
        z[CLOSURE:, 0] += 3.0 * level  # after the closure, the outcome: set by how shaky the plan is
        return z, a

    return _episodes(n, seed, draw)


def test_the_fit_reads_what_the_chunk_step_size_decides_and_z_t_does_not():
    cache, closures = _shaky_episodes(30)
    cfg = ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3)
    rows = anchor_rows(cache.episode, closures, cfg.k_pre, cfg.jitter, 1, K)
    forecaster = LatentForecaster(D, A, K)
    record = fit_forecaster(forecaster, cache, rows, cfg)
    assert bool(forecaster.fitted) and record["windows"] == 90 and record["episodes"] == 30
    assert record["alpha"] in cfg.alphas and set(record["cv_mse"]) == set(cfg.alphas)
    assert min(record["cv_mse"].values()) < 0.25 * record["persistence_mse"]

    new, new_closures = _shaky_episodes(10, seed=1)  # episodes it never saw
    test_rows = anchor_rows(new.episode, new_closures, cfg.k_pre, cfg.jitter, 1, K)
    chunks = new.actions[test_rows[:, None] + torch.arange(K)]  # (M, K, A)
    target = new.latents[test_rows + K]

    def mse(f: LatentForecaster) -> float:
        return float(((f(new.latents[test_rows], chunks) - target) ** 2).mean())

    persistence = float(((new.latents[test_rows] - target) ** 2).mean())
    assert mse(forecaster) < 0.25 * persistence
    blind = LatentForecaster(D, A, K)  # the same fit without the step-size block
    blind.load_state_dict(forecaster.state_dict())
    blind.weight[:, D : D + A] = 0.0
    assert mse(blind) > 3 * mse(forecaster)


def _offset_episodes(n: int, seed: int = 0) -> tuple[EpisodeLatents, dict[int, list[int]]]:
    """Episodes whose z_t shows a signed offset and whose outcome after the closure is its size, |offset|: a
    miss to either side fails alike, which no linear map of z_t reads (the sign averages it away)."""

    def draw(ep: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        offset = 2 * torch.rand(1, generator=g).item() - 1
        z = torch.randn(T, D, generator=g) * 0.05
        z[:, 1] += offset
        z[CLOSURE:, 0] += 3.0 * abs(offset)
        return z, torch.randn(T, A, generator=g) * 0.1

    return _episodes(n, seed, draw)


def test_the_kernel_forecaster_reads_an_outcome_no_linear_map_of_z_t_reads():
    cache, closures = _offset_episodes(60)
    cfg = ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3, landmarks=1024)
    rows = anchor_rows(cache.episode, closures, cfg.k_pre, cfg.jitter, 1, K)
    kernel, linear = LatentForecaster(D, A, K, landmarks=1024), LatentForecaster(D, A, K)
    record = fit_forecaster(kernel, cache, rows, cfg)
    fit_forecaster(linear, cache, rows, cfg)
    # fewer windows (180) than landmarks: every window is one, the unused landmarks carry no weight
    assert record["kernel"]["landmarks"] == 180 and record["kernel"]["gamma"] > 0
    assert kernel.coef[180:].abs().sum() == 0 and kernel.coef[:180].abs().sum() > 0

    new, new_closures = _offset_episodes(20, seed=1)
    test_rows = anchor_rows(new.episode, new_closures, cfg.k_pre, cfg.jitter, 1, K)
    chunks = new.actions[test_rows[:, None] + torch.arange(K)]  # (M, K, A)
    size = new.latents[test_rows + K, 0]  # (M,) the outcome, 3 |offset|

    def error(f: LatentForecaster) -> float:  # MSE of the outcome dimension
        return float(((f(new.latents[test_rows], chunks)[:, 0] - size) ** 2).mean())

    spread = float(((size - size.mean()) ** 2).mean())  # what a constant forecast of it errs by
    assert error(linear) > 0.7 * spread  # the linear map reads none of it
    assert error(kernel) < 0.25 * spread and error(kernel) < 0.25 * error(linear)  # here 0.20, 1.08, 0.92


def _miss_episodes(n: int, seed: int = 0) -> tuple[EpisodeLatents, dict[int, list[int]]]:
    """Pairs of episodes whose z_t shows where the object is (dimension 1) and whose plans aim at it with a miss
    of one size to either side (action 0's mean is where +- miss); the outcome after the closure is the miss's
    size. Neither z_t nor the plan alone shows it, and no linear map of both reads it (the pair cancels)."""
    pair = {}

    def draw(ep: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        if ep % 2 == 0:  # a new pair: where in -1 .. 1, a miss of 0 .. 0.3 (the object varies more)
            pair.update(
                where=2 * torch.rand(1, generator=g).item() - 1, miss=0.3 * torch.rand(1, generator=g).item()
            )
        z = torch.randn(T, D, generator=g) * 0.05
        z[:, 1] += pair["where"]
        z[CLOSURE:, 0] += 10.0 * pair["miss"]
        a = torch.randn(T, A, generator=g) * 0.05
        a[:, 0] += pair["where"] + (pair["miss"] if ep % 2 == 0 else -pair["miss"])
        return z, a

    return _episodes(n, seed, draw)


def test_the_plan_residual_reads_a_miss_to_either_side_that_the_linear_forecaster_cannot():
    cache, closures = _miss_episodes(80)
    cfg = ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3, plan_residual=True)
    rows = anchor_rows(cache.episode, closures, cfg.k_pre, cfg.jitter, 1, K)
    residual, linear = LatentForecaster(D, A, K, plan_residual=True), LatentForecaster(D, A, K)
    record = fit_forecaster(residual, cache, rows, cfg)
    fit_forecaster(linear, cache, rows, ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3))
    # the plan map reads where the plan aims from z_t: about half of the summary's spread (the miss is the rest)
    assert record["plan"]["alpha"] in PLAN_ALPHAS and 0.2 < record["plan"]["r2"] < 0.9
    assert residual.weight.shape == (D, D + 4 * A) and residual.summary_high.shape == (4 * A,)

    new, new_closures = _miss_episodes(30, seed=1)
    test_rows = anchor_rows(new.episode, new_closures, cfg.k_pre, cfg.jitter, 1, K)
    chunks = new.actions[test_rows[:, None] + torch.arange(K)]  # (M, K, A)
    size = new.latents[test_rows + K, 0]  # (M,) the outcome, 10 x the miss's size

    def error(f: LatentForecaster) -> float:  # MSE of the outcome dimension
        return float(((f(new.latents[test_rows], chunks)[:, 0] - size) ** 2).mean())

    spread = float(((size - size.mean()) ** 2).mean())
    assert error(linear) > 0.7 * spread  # the linear map reads none of it
    assert error(residual) < 0.5 * spread and error(residual) < 0.5 * error(linear)  # here 0.21, 0.57, 0.79


def test_a_larger_gamma_scale_gives_a_narrower_kernel():
    cache, closures = _offset_episodes(20)
    rows = anchor_rows(cache.episode, closures, 2, 1, 1, K)
    gammas = [
        fit_forecaster(
            LatentForecaster(D, A, K, landmarks=8),
            cache,
            rows,
            ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3, landmarks=8, gamma_scale=scale),
        )["kernel"]["gamma"]
        for scale in (1.0, 4.0)
    ]
    assert gammas[1] == pytest.approx(4 * gammas[0])


def test_windows_that_are_all_alike_are_a_clear_error_for_the_kernel_forecaster():
    cache, closures = _offset_episodes(10)
    cache.latents.zero_()
    cache.actions.zero_()
    rows = anchor_rows(cache.episode, closures, 2, 1, 1, K)
    cfg = ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3)
    with pytest.raises(ValueError, match=r"30 anchored windows are \(nearly\) all alike.*landmarks=0"):
        fit_forecaster(LatentForecaster(D, A, K, landmarks=16), cache, rows, cfg)


def test_the_ridge_strength_is_chosen_on_held_out_folds_clamped_as_the_fitted_forecaster_clamps():
    cache, closures = _shaky_episodes(30)
    # one episode's plan 20x shakier than any other, its outcome like the shakiest's
    wild = cache.episode == 0
    cache.actions[wild] *= 20.0 / cache.actions[wild].std()
    cache.latents[wild & (torch.arange(len(cache.episode)) % T >= CLOSURE), 0] = 3.3
    cfg = ForecasterConfig(fit=True, k_pre=2, jitter=1, folds=3, alphas=[0.3, 1.0])
    rows = anchor_rows(cache.episode, closures, cfg.k_pre, cfg.jitter, 1, K)
    record = fit_forecaster(LatentForecaster(D, A, K), cache, rows, cfg)
    # unclamped, the wild fold's forecast extrapolates far: CV MSE about 10x persistence's (12.2 vs 1.24)
    assert max(record["cv_mse"].values()) < 0.5 * record["persistence_mse"]


def test_the_summary_is_clamped_to_its_fitted_range_and_only_real_excursions_are_counted():
    forecaster = LatentForecaster(D, A, K)
    forecaster.fitted.fill_(True)
    forecaster.weight.normal_()
    forecaster.summary_low.copy_(torch.tensor([0.0, 0.0, 0.0, -1.0, -1.0, 0.5]))  # last: constant when fit
    forecaster.summary_high.copy_(torch.tensor([1.0, 1.0, 1.0, 1.0, 1.0, 0.5]))
    z = torch.zeros(3, D)
    steady = torch.zeros(3, K, A)
    steady[..., 2] = 0.5  # every summary value inside, the constant one at its value
    far = steady.clone()
    far[1, :, 0] = 3.0  # mean of action 0: 3.0, far above its range (-1 .. 1)
    near = steady.clone()
    near[2, :, 0] = 1.04  # 2 % of the width beyond: not counted, still clamped
    drifted = steady.clone()
    drifted[:, :, 2] = 0.5 + 1e-3  # the constant value off by rounding: no weight, not counted
    assert forecaster.outside_range(steady).tolist() == [0, 0, 0]
    assert forecaster.outside_range(far).tolist() == [0, 1, 0]
    assert forecaster.outside_range(near).tolist() == [0, 0, 0]
    assert forecaster.outside_range(drifted).tolist() == [0, 0, 0]
    at_bound = steady.clone()
    at_bound[1, :, 0] = 1.0
    assert torch.allclose(forecaster(z, far)[1], forecaster(z, at_bound)[1])  # clamped: as if at the bound
    assert torch.allclose(forecaster(z, near)[2], forecaster(z, at_bound)[1])


def test_an_unfit_forecaster_and_a_chunk_of_another_length_are_refused():
    forecaster = LatentForecaster(D, A, K)
    with pytest.raises(RuntimeError, match=r"never fit.*--forecaster\.fit=true"):
        forecaster(torch.zeros(1, D), torch.zeros(1, K, A))
    forecaster.fitted.fill_(True)
    with pytest.raises(ValueError, match=r"z_\{t\+6\} from a 6-step chunk; got a chunk of 5 steps"):
        forecaster(torch.zeros(1, D), torch.zeros(1, K - 1, A))


def test_too_few_episodes_for_the_folds_is_a_clear_error():
    cache, closures = _shaky_episodes(2)
    rows = anchor_rows(cache.episode, closures, 2, 1, 1, K)
    with pytest.raises(
        ValueError, match=r"at least forecaster\.folds=5 episodes; 6 anchored windows come from 2"
    ):
        fit_forecaster(LatentForecaster(D, A, K), cache, rows, ForecasterConfig(fit=True, k_pre=2))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"k_pre": -1}, "forecaster.k_pre must be an integer >= 0"),
        ({"jitter": 1.5}, "forecaster.jitter must be an integer >= 0"),
        ({"alphas": []}, "forecaster.alphas must be a non-empty list"),
        ({"alphas": [1.0, 0.0]}, "forecaster.alphas must be a non-empty list of positive values"),
        ({"folds": 1}, "forecaster.folds must be an integer >= 2, got 1"),
        ({"landmarks": -1}, r"forecaster.landmarks must be an integer >= 0 \(windows; 0: the linear"),
        ({"gamma_scale": 0.0}, "forecaster.gamma_scale must be > 0, got 0.0"),
        ({"plan_residual": "yes"}, "forecaster.plan_residual must be true or false, got 'yes'"),
        ({"segments": 0}, r"forecaster.segments must be an integer >= 1 \(parts of the chunk\), got 0"),
    ],
)
def test_config_names_the_bad_value(overrides, message):
    with pytest.raises(ValueError, match=message):
        ForecasterConfig(**overrides)
