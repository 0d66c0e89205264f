"""A K-step forecaster of the latent: z_hat_{t+K} = f([z_t, s(chunk), m(chunk)]), fit without labels.

The autoregressive predictor, trained by next-latent regression, learns what dominates that loss: where the
arm goes. On the benchmark it learns none of what decides a grasp (its rollout reads the outcome no better than
z_t at any step k, docs/results.md "Where the rollout loses the outcome"). This forecaster is fit in closed
form on the same unlabelled latents (no grasp labels), on windows anchored where the guard reads the world
model: k_pre frames before each gripper closure the trigger finds. Its input summarises the chunk by two
per-dimension statistics: ``s`` = mean |a_{k+1} - a_k| (how far and how unevenly the plan moves each joint,
sign discarded) and ``m`` = mean a_k (where it goes); with ``segments`` S > 1, m is replaced by the mean
action of each of the chunk's S consecutive parts, m_1 .. m_S (where it goes, and when). A world model that
carries one (``forecast_horizon`` = K > 0) gives the guard this forecast as its z_hat_{t+K}; its autoregressive
rollout stays for the diagnostics.

A linear map of [z_t, s, m] cannot read a failure that comes from a plan missing to either side of where the
scene says it should go (a grasp too far left or too far right, a closure too early or too late, fail alike),
and neither can a linear probe of its forecast. With ``plan_residual`` (the world model's
``forecast_plan_residual``) the input also carries r = |[s, m] - P z_t|: how far each summary value lies from
the plan a ridge map P (fit on the same windows) expects from the scene, sign discarded. The forecaster can
then map a plan that is unusual for its scene onto the future it had in the fitting windows.

Two forms, set by the world model's ``forecast_landmarks`` (R):
- R = 0, the default: the linear map W x + b of the block-scaled input x.
- R > 0: kernel ridge regression with a Gaussian (RBF) kernel on R landmark windows (Nystroem's approximation,
  scikit-learn's), z_hat = sum_r c_r exp(-gamma |u - l_r|^2) + b on the standardised input u, with gamma =
  ``gamma_scale`` / the median squared distance between standardised windows (the median heuristic). It can
  represent what a linear map cannot (a miss to either side fails alike), and it reproduces the futures of the
  episodes it was fit on far better than those of new ones: the guard's probe, fit on those, then reads new
  episodes worse (docs/results.md, "Tried on 2026-12-19"; ``contactguard-bench --only='[forecaster]'``).

``fit_forecaster`` picks the ridge strength by the K-step error on held-out episodes (grouped folds) and
refits on every window. Both summary blocks are divided by their root mean square over the fitting windows
(one scale per block, kept in ``feature_scale``). A linear map extrapolates without bound, so each summary
value is clamped to the range it had over the fitting windows (``summary_low`` .. ``summary_high``): a plan
unlike any it was fit on gets the forecast of the nearest fitted one, and ``outside_range`` counts the values
clamped (the guard writes it into the decision's reason).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from sklearn.kernel_approximation import Nystroem
from sklearn.linear_model import Ridge
from sklearn.model_selection import GroupKFold
from sklearn.preprocessing import StandardScaler
from torch import Tensor, nn

from lerobot_contactguard.world_model.latent_training import EpisodeLatents, WindowSampler

OUTSIDE_MARGIN = 0.05
"""A chunk summary value counts as outside the forecaster's fitted range beyond this fraction of its width."""
PLAN_ALPHAS = (0.1, 1.0, 10.0, 100.0, 1000.0)
"""Ridge strengths tried for the plan map P (on z_t; chosen by held-out error on each fit's own folds, so a
refit at the forecaster's one chosen strength still chooses its own)."""
MEDIAN_SAMPLE = 1000
"""Windows (a fixed-seed subset) whose pairwise distances give the kernel's median heuristic."""


def chunk_summary(actions: Tensor, segments: int = 1) -> Tensor:
    """actions (B, K, A) normalised -> (B, (1 + S) A): [mean_k |a_{k+1} - a_k|, then the mean action of each
    of the S consecutive parts of the chunk, as even as K allows] per action dimension; S = 1: [s, m]."""
    if actions.ndim != 3 or actions.shape[1] < max(2, segments):
        raise ValueError(
            f"chunk_summary expects actions (B, K, A) with K >= 2 and K >= segments={segments}, got "
            f"{tuple(actions.shape)}."
        )
    steps = (actions[:, 1:] - actions[:, :-1]).abs().mean(1)  # (B, A)
    means = [part.mean(1) for part in torch.tensor_split(actions, segments, dim=1)]  # S x (B, A)
    return torch.cat([steps, *means], dim=-1)  # (B, (1 + S) A)


class LatentForecaster(nn.Module):
    """z_t (B, D) and a K-step chunk (B, K, A) -> z_hat_{t+K} (B, D); weights set by ``fit_forecaster``.

    ``landmarks`` R > 0 makes it the kernel forecaster on R landmark windows, 0 the linear one;
    ``plan_residual`` adds the summary's residual from the plan the scene predicts (as many inputs again);
    ``segments`` S > 1 summarises where the chunk goes by the mean action of each of its S parts.
    Everything is a buffer (saved in the world model's model.safetensors, never trained by gradient);
    ``fitted`` is False until ``fit_forecaster`` ran, and an unfitted forecaster refuses to forecast.
    """

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        horizon: int,
        landmarks: int = 0,
        plan_residual: bool = False,
        segments: int = 1,
    ):
        super().__init__()
        if not isinstance(segments, int) or not 1 <= segments <= horizon:
            raise ValueError(
                f"the forecaster's segments must be an integer in 1..{horizon} (parts of its {horizon}-step "
                f"chunk), got {segments!r}."
            )
        n_plan = (1 + segments) * action_dim  # [s, m_1 .. m_S]
        n_summary = 2 * n_plan if plan_residual else n_plan  # and, with the residual, r
        n_in = latent_dim + n_summary
        self.latent_dim, self.action_dim, self.horizon, self.n_landmarks = (
            latent_dim,
            action_dim,
            horizon,
            landmarks,
        )
        self.plan_residual, self.segments = plan_residual, segments
        if landmarks:
            self.register_buffer("feature_mean", torch.zeros(n_in))  # standardisation of the scaled input
            self.register_buffer("feature_std", torch.ones(n_in))
            self.register_buffer("landmarks", torch.zeros(landmarks, n_in))  # standardised; unused rows: 0
            self.register_buffer("coef", torch.zeros(landmarks, latent_dim))  # unused landmarks: zero rows
            self.register_buffer("gamma", torch.tensor(0.0))
        else:
            self.register_buffer("weight", torch.zeros(latent_dim, n_in))
        if plan_residual:  # P: the scaled summary the scene predicts, plan_weight z_t + plan_bias
            self.register_buffer("plan_weight", torch.zeros(n_plan, latent_dim))
            self.register_buffer("plan_bias", torch.zeros(n_plan))
        self.register_buffer("bias", torch.zeros(latent_dim))
        self.register_buffer("feature_scale", torch.ones(n_in))
        self.register_buffer("summary_low", torch.zeros(n_summary))  # scaled, set by the fit
        self.register_buffer("summary_high", torch.zeros(n_summary))
        self.register_buffer("fitted", torch.tensor(False))

    def unfitted_copy(self) -> LatentForecaster:
        """A new, unfitted forecaster of the same form (sizes, landmarks, plan residual, segments)."""
        return LatentForecaster(
            self.latent_dim,
            self.action_dim,
            self.horizon,
            self.n_landmarks,
            self.plan_residual,
            self.segments,
        )

    def features(self, z: Tensor, actions: Tensor) -> Tensor:
        """(B, D + P) scaled inputs: [z_t, chunk summary (P = (1 + S) A)] / feature_scale, the summary clamped
        to its fitted range; (B, D + 2P) with the plan residual r (scaled, clamped) after them."""
        summary = self._scaled_summary(actions)  # (B, P)
        if self.plan_residual:
            expected = z @ self.plan_weight.T + self.plan_bias  # (B, P)
            residual = (summary - expected).abs() / self.feature_scale[self.latent_dim + summary.shape[1] :]
            summary = torch.cat([summary, residual], dim=-1)  # (B, 2P)
        return torch.cat([z, summary.clamp(self.summary_low, self.summary_high)], dim=-1)

    def outside_range(self, actions: Tensor) -> Tensor:
        """(B,) int64: how many of each chunk's P summary values lie beyond their fitted range by more than
        ``OUTSIDE_MARGIN`` of its width. A value that was constant over the fitting windows (an idle arm's) is
        not counted: ridge gives it no weight, so clamping it changes nothing."""
        summary = self._scaled_summary(actions)  # (B, P)
        n = summary.shape[1]
        low, high = self.summary_low[:n], self.summary_high[:n]  # (P,)
        width = high - low
        margin = OUTSIDE_MARGIN * width
        beyond = (summary < low - margin) | (summary > high + margin)  # (B, P)
        return (beyond & (width > 0)).sum(-1)

    def _scaled_summary(self, actions: Tensor) -> Tensor:
        """actions (B, K, A) -> (B, P) chunk summary / its block scales; names a chunk of another length."""
        if actions.shape[1] != self.horizon:
            raise ValueError(
                f"the forecaster predicts z_{{t+{self.horizon}}} from a {self.horizon}-step chunk; got a "
                f"chunk of {actions.shape[1]} steps (actions {tuple(actions.shape)})."
            )
        summary = chunk_summary(actions, self.segments)  # (B, P)
        return summary / self.feature_scale[self.latent_dim : self.latent_dim + summary.shape[1]]

    def forward(self, z: Tensor, actions: Tensor) -> Tensor:
        """z (B, D), actions (B, K, A) normalised -> z_hat_{t+K} (B, D)."""
        if not bool(self.fitted):
            raise RuntimeError(
                "this world model's forecaster was never fit (forecast_horizon > 0 but no weights): run "
                "contactguard-train-predictor with --forecaster.fit=true on it."
            )
        x = self.features(z, actions)  # (B, D + P)
        if not self.n_landmarks:
            return x @ self.weight.T + self.bias  # (B, D)
        u = (x - self.feature_mean) / self.feature_std  # (B, D + P)
        kernel = torch.exp(-self.gamma * torch.cdist(u, self.landmarks).square())  # (B, R)
        return kernel @ self.coef + self.bias  # (B, D)


@dataclass
class ForecasterConfig:
    """How ``contactguard-train-predictor`` fits the forecaster (``--forecaster.*``).

    Attributes:
        fit: fit it after the predictor trains and keep it in the written world model, whose guard then reads
            the forecast. Default False.
        landmarks: R, landmark windows of the kernel forecaster (drawn at random, fixed seed, from the fitting
            windows; fewer when there are fewer windows), or 0 for the linear forecaster. Default 0: the
            kernel forecaster reproduces the futures of the episodes it was fit on far better than those of
            new ones, and its guard read the test split worse (docs/results.md, "Tried on 2026-12-19").
        segments: S, the consecutive parts of the chunk whose mean actions summarise where it goes (the
            summary is [s, m_1 .. m_S], (1 + S) A values); 1: the whole chunk's mean m. Default 1.
        plan_residual: add r = |[s, m] - P z_t| to the input, each chunk summary value's distance from the one
            a ridge map P of the scene (z_t) predicts (its strength one of ``PLAN_ALPHAS``, chosen by held-out
            error on the same grouped folds). Default False.
        gamma_scale: the kernel's gamma is this over the median squared distance between standardised
            windows (unitless). Default 1.0 (the median heuristic).
        k_pre: frames between the anchor and the gripper closure, as the guard's (``contactguard-fit``'s)
            k_pre. Default 15 (the paper's).
        jitter: windows are anchored k_pre +- jitter frames before each closure (frames), for the offsets at
            which a chunked policy's decision may come. Default 4.
        alphas: ridge strengths tried (unitless; on the kernel features, or on the block-scaled input of the
            linear forecaster). Default 0.01 .. 300.
        folds: episode-grouped folds that choose the ridge strength by held-out K-step MSE. Default 5.
    """

    fit: bool = False
    landmarks: int = 0
    segments: int = 1
    plan_residual: bool = False
    gamma_scale: float = 1.0
    k_pre: int = 15
    jitter: int = 4
    alphas: list[float] = field(
        default_factory=lambda: [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0]
    )
    folds: int = 5

    def __post_init__(self) -> None:
        if not isinstance(self.segments, int) or self.segments < 1:
            raise ValueError(
                f"forecaster.segments must be an integer >= 1 (parts of the chunk), got {self.segments!r}."
            )
        for name in ("k_pre", "jitter", "landmarks"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                unit = "windows; 0: the linear forecaster" if name == "landmarks" else "frames"
                raise ValueError(f"forecaster.{name} must be an integer >= 0 ({unit}), got {value!r}.")
        if not isinstance(self.plan_residual, bool):
            raise ValueError(f"forecaster.plan_residual must be true or false, got {self.plan_residual!r}.")
        if not self.gamma_scale > 0:
            raise ValueError(f"forecaster.gamma_scale must be > 0, got {self.gamma_scale!r}.")
        if not self.alphas or any(a <= 0 for a in self.alphas):
            raise ValueError(
                f"forecaster.alphas must be a non-empty list of positive values, got {self.alphas}."
            )
        if not isinstance(self.folds, int) or self.folds < 2:
            raise ValueError(f"forecaster.folds must be an integer >= 2, got {self.folds!r}.")


def anchor_rows(
    episode: Tensor, closures: dict[int, list[int]], k_pre: int, jitter: int, n_context: int, horizon: int
) -> Tensor:
    """Rows of a cache (``episode`` (N,), frames in order) anchored k_pre +- jitter frames before each closure
    frame of ``closures`` (episode id -> episode-relative frames) whose C context frames and target z_{t+K}
    lie in the same episode. (M,) int64, sorted."""
    ids, counts = torch.unique_consecutive(episode, return_counts=True)  # (E,), (E,)
    starts = torch.cumsum(counts, 0) - counts
    first = dict(zip(ids.tolist(), starts.tolist(), strict=True))
    length = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    rows = set()
    for ep, frames in closures.items():
        if ep not in first:
            continue
        for closure in frames:
            for anchor in range(closure - k_pre - jitter, closure - k_pre + jitter + 1):
                if n_context - 1 <= anchor and anchor + horizon < length[ep]:
                    rows.add(first[ep] + anchor)
    return torch.tensor(sorted(rows), dtype=torch.long)


def fit_forecaster(
    forecaster: LatentForecaster, cache: EpisodeLatents, rows: Tensor, cfg: ForecasterConfig
) -> dict:
    """Fit ``forecaster`` in place on the windows anchored at ``rows`` of ``cache``; returns its record.

    The record has ``windows``, ``episodes``, ``alpha`` (chosen), ``cv_mse`` (ridge strength -> mean
    held-out-fold MSE of z_hat_{t+K}), ``persistence_mse`` (z_t for z_{t+K}, the same folds' windows) and
    ``plan`` (None, or the plan map's chosen ``alpha`` and the held-out-fold ``r2`` of the summary it
    predicts from z_t). The plan map and the block scales are fit on every window before the folds choose the
    ridge strength (a D -> P map on thousands of windows); a refit without some episodes
    (``evaluation/cross_fit.py``) refits them too.
    """
    horizon = forecaster.horizon
    groups = cache.episode[rows].numpy()
    n_episodes = len(np.unique(groups))
    if n_episodes < cfg.folds:
        raise ValueError(
            f"fitting the forecaster needs windows from at least forecaster.folds={cfg.folds} episodes; "
            f"{len(rows)} anchored windows come from {n_episodes} (too few gripper closures found?)."
        )
    raw, target = window_inputs(cache, rows, horizon, forecaster.segments)  # (M, D + P), (M, D)
    latent_dim, action_dim = cache.latents.shape[1], cache.actions.shape[1]
    scale = _block_scale(raw, latent_dim, action_dim)
    x = raw / scale
    folds = list(GroupKFold(cfg.folds).split(x, target, groups))
    plan = None
    if forecaster.plan_residual:
        plan_map, plan = _fit_plan_map(x[:, :latent_dim], x[:, latent_dim:], folds)
        residual = np.abs(x[:, latent_dim:] - plan_map.predict(x[:, :latent_dim]))  # (M, P)
        residual_scale = _block_scale(residual, 0, action_dim)
        x = np.concatenate([x, residual / residual_scale], axis=1)  # (M, D + 2P)
        scale = np.concatenate([scale, residual_scale])
        forecaster.plan_weight.copy_(torch.from_numpy(plan_map.coef_))
        forecaster.plan_bias.copy_(torch.from_numpy(np.asarray(plan_map.intercept_)))
    held_out = [_clamped_summary(x[te], x[tr], latent_dim) for tr, te in folds]  # as the fitted one clamps
    gamma = _median_gamma(x, cfg.gamma_scale) if forecaster.n_landmarks else None
    fold_maps = [_kernel_map(x[tr], forecaster.n_landmarks, gamma) for tr, _ in folds]
    fold_inputs = [
        (_transform(kmap, x[tr]), _transform(kmap, x_te))
        for kmap, (tr, _), x_te in zip(fold_maps, folds, held_out, strict=True)
    ]
    cv_mse = {float(alpha): _held_out_mse(alpha, folds, fold_inputs, target) for alpha in cfg.alphas}
    alpha = min(cv_mse, key=cv_mse.get)
    kmap = _kernel_map(x, forecaster.n_landmarks, gamma)
    ridge = Ridge(alpha=alpha).fit(_transform(kmap, x), target)
    _store(forecaster, kmap, ridge, gamma)
    forecaster.bias.copy_(torch.from_numpy(np.asarray(ridge.intercept_)))
    forecaster.feature_scale.copy_(torch.from_numpy(scale))
    low, high = _summary_range(x, latent_dim)
    forecaster.summary_low.copy_(torch.from_numpy(low))
    forecaster.summary_high.copy_(torch.from_numpy(high))
    forecaster.fitted.fill_(True)
    persistence = float(np.mean([((raw[te, :latent_dim] - target[te]) ** 2).mean() for _, te in folds]))
    kernel = (
        None
        if kmap is None
        else {"landmarks": len(kmap[1].components_), "gamma": gamma, "gamma_scale": cfg.gamma_scale}
    )
    return {
        "windows": len(rows),
        "episodes": n_episodes,
        "kernel": kernel,
        "plan": plan,
        "alpha": alpha,
        "cv_mse": cv_mse,
        "persistence_mse": persistence,
    }


def window_inputs(
    cache: EpisodeLatents, rows: Tensor, horizon: int, segments: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """The unscaled forecaster inputs [z_t, chunk summary] (M, D + P) of the windows anchored at ``rows`` of
    ``cache`` and their real z_{t+K} (M, D), float64; z_{t+K} lies inside the episode for anchored rows."""
    now, chunks, targets, _ = WindowSampler(cache, 1, horizon).windows(
        rows
    )  # (M, 1, D), (M, K, A), (M, K, D)
    raw = torch.cat([now[:, -1], chunk_summary(chunks, segments)], dim=-1)  # (M, D + P)
    return raw.double().numpy(), targets[:, -1].double().numpy()


def _held_out_mse(alpha: float, folds: list, inputs: list, target: np.ndarray) -> float:
    """The mean over ``folds`` (train, held-out rows) of the MSE to ``target`` (M, n) of a ridge at ``alpha``
    fit on each fold's training rows; ``inputs``: each fold's (training, held-out) input rows."""
    errors = [
        ((Ridge(alpha=alpha).fit(x_tr, target[tr]).predict(x_te) - target[te]) ** 2).mean()
        for (tr, te), (x_tr, x_te) in zip(folds, inputs, strict=True)
    ]
    return float(np.mean(errors))


def _fit_plan_map(z: np.ndarray, summary: np.ndarray, folds: list) -> tuple[Ridge, dict]:
    """P: the ridge map z (M, D) -> summary (M, (1 + S) A) at the strength of ``PLAN_ALPHAS`` with the lowest
    held-out MSE over ``folds``, refit on every window; and its record (``alpha``, held-out ``r2``)."""
    inputs = [(z[tr], z[te]) for tr, te in folds]
    mse = {alpha: _held_out_mse(alpha, folds, inputs, summary) for alpha in PLAN_ALPHAS}
    alpha = min(mse, key=mse.get)
    spread = float(np.mean([((summary[te] - summary[tr].mean(0)) ** 2).mean() for tr, te in folds]))
    r2 = 1.0 - mse[alpha] / spread if spread > 0 else 0.0
    return Ridge(alpha=alpha).fit(z, summary), {"alpha": alpha, "r2": r2}


def _median_gamma(x: np.ndarray, gamma_scale: float) -> float:
    """gamma_scale / the median squared distance between the standardised rows of ``x`` (M, n_in), over a
    fixed-seed subset of at most ``MEDIAN_SAMPLE`` of them."""
    u = StandardScaler().fit_transform(x)
    if len(u) > MEDIAN_SAMPLE:
        u = u[np.random.default_rng(0).choice(len(u), MEDIAN_SAMPLE, replace=False)]
    squared = ((u[:, None] - u[None]) ** 2).sum(-1)[np.triu_indices(len(u), 1)]  # (M (M - 1) / 2,)
    median = float(np.median(squared))
    if not median > 0:
        raise ValueError(
            f"the forecaster's {len(x)} anchored windows are (nearly) all alike: the median squared distance "
            f"between them is {median}; the kernel forecaster needs varied windows (or "
            "--forecaster.landmarks=0)."
        )
    return gamma_scale / median


def _kernel_map(x: np.ndarray, landmarks: int, gamma: float | None) -> tuple[StandardScaler, Nystroem] | None:
    """The kernel forecaster's input map fit on ``x`` (M, n_in): standardisation, then Nystroem's RBF features
    on min(landmarks, M) landmark rows of ``x``; None for the linear forecaster (``landmarks`` 0)."""
    if not landmarks:
        return None
    scaler = StandardScaler().fit(x)
    n = min(landmarks, len(x))
    nystroem = Nystroem(kernel="rbf", gamma=gamma, n_components=n, random_state=0).fit(scaler.transform(x))
    return scaler, nystroem


def _transform(kmap: tuple[StandardScaler, Nystroem] | None, x: np.ndarray) -> np.ndarray:
    """``x`` (M, n_in) -> the ridge's input: (M, R) kernel features, or ``x`` itself for the linear one."""
    return x if kmap is None else kmap[1].transform(kmap[0].transform(x))


def _store(forecaster: LatentForecaster, kmap, ridge: Ridge, gamma: float | None) -> None:
    """Copy the fitted map into ``forecaster``'s buffers. Nystroem's features are K(u, landmarks) @ N^T, so
    the ridge's W (D, R) folds into one coefficient per landmark, N^T W^T (R, D); unused landmarks stay 0."""
    if kmap is None:
        forecaster.weight.copy_(torch.from_numpy(ridge.coef_))
        return
    scaler, nystroem = kmap
    n = len(nystroem.components_)
    forecaster.feature_mean.copy_(torch.from_numpy(scaler.mean_))
    forecaster.feature_std.copy_(torch.from_numpy(scaler.scale_))
    forecaster.landmarks.zero_()[:n] = torch.from_numpy(nystroem.components_)
    forecaster.coef.zero_()[:n] = torch.from_numpy(nystroem.normalization_.T @ ridge.coef_.T)
    forecaster.gamma.fill_(gamma)


def _summary_range(x: np.ndarray, latent_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(nA,) lowest and highest value of each summary column of ``x`` (M, D + nA; n = 4 with the plan
    residual): the range a fit clamps to."""
    return x[:, latent_dim:].min(0), x[:, latent_dim:].max(0)


def _clamped_summary(x: np.ndarray, fitted: np.ndarray, latent_dim: int) -> np.ndarray:
    """``x`` (M, D + nA) with its summary columns clamped to their range over ``fitted`` (N, D + nA)."""
    low, high = _summary_range(fitted, latent_dim)  # (nA,)
    return np.concatenate([x[:, :latent_dim], np.clip(x[:, latent_dim:], low, high)], axis=1)


def _block_scale(raw: np.ndarray, latent_dim: int, action_dim: int) -> np.ndarray:
    """(D + nA,) ones for the first D (latent) columns of ``raw``, then one root mean square per block of A
    summary columns (1 where a block is all zero)."""
    scale = np.ones(raw.shape[1])
    for begin in range(latent_dim, raw.shape[1], action_dim):
        block = raw[:, begin : begin + action_dim]
        rms = float(np.sqrt((block**2).mean()))
        scale[begin : begin + action_dim] = rms if rms > 0 else 1.0
    return scale


@torch.no_grad()
def anchored_errors(
    world_model, forecaster: LatentForecaster, cache: EpisodeLatents, rows: Tensor
) -> dict[str, float]:
    """MSE of z_hat_{t+K} to the real z_{t+K} on the windows anchored at ``rows``: ``forecast`` (a fitted
    ``forecaster``), ``rollout`` (the world model's autoregressive predictor) and ``persistence`` (z_t)."""
    sampler = WindowSampler(cache, int(world_model.config.n_context), forecaster.horizon)
    context, actions, targets, _ = sampler.windows(rows)  # (M, C, D), (M, K, A), (M, K, D)
    predictions = {
        "forecast": forecaster(context[:, -1], actions),
        "rollout": world_model.rollout(context, actions)[:, -1],
        "persistence": context[:, -1],
    }
    return {name: float(((z - targets[:, -1]) ** 2).mean()) for name, z in predictions.items()}
