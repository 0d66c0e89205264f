"""SIGReg: sketched isotropic Gaussian regulariser (Epps-Pulley statistic on random 1-D projections).

For M random unit directions u_m and projections h_i = <z_i, u_m> over a batch of N latents,

    T_m = N * integral_0^t_max |phi_N(t) - exp(-t^2/2)|^2 exp(-t^2/2) dt,
    phi_N(t) = mean_i exp(i t h_i),

computed with the trapezoid rule on ``knots`` points (the integrand is even in t, so t >= 0 suffices),
then averaged over directions (and over any leading axes, e.g. time).

Multi-process training: the directions come from a ``torch.Generator`` seeded by ``(seed, call
counter)``, so every rank draws the same ones at the same step, and phi_N is a mean over the *global*
batch: under ``torch.distributed`` the per-rank sums of cos/sin and the counts are all-reduced with
``torch.distributed.nn.functional.all_reduce`` (differentiable), so every rank returns the same value,
the single-process value on the concatenated batch. Its backward all-reduces the gradient too, so each
rank's gradient w.r.t. its local latents is ``world_size`` times the single-process one; DDP's gradient
averaging divides that back out, giving the gradient of the global statistic.
"""

import torch
import torch.distributed as dist
from torch import Tensor, nn

_SEED_STRIDE = 1_000_003


def _is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _global_sum(x: Tensor) -> Tensor:
    """Sum over ranks, differentiable (identity in a single process)."""
    if not _is_distributed():
        return x
    from torch.distributed.nn.functional import all_reduce

    return all_reduce(x, op=dist.ReduceOp.SUM)


class SIGReg(nn.Module):
    """Epps-Pulley SIGReg on ``directions`` random projections, identical on every rank.

    Args:
        directions: M, random unit directions per call. Paper: 512.
        knots: trapezoid knots over [0, t_max]. Paper: 17.
        t_max: upper integration limit. Paper: 3.
        seed: base seed of the directions; the call counter is mixed in, so directions change per call.
    """

    def __init__(self, directions: int = 512, knots: int = 17, t_max: float = 3.0, seed: int = 0):
        super().__init__()
        if directions < 1 or knots < 2 or t_max <= 0:
            raise ValueError(
                f"SIGReg needs directions >= 1, knots >= 2, t_max > 0; got {directions}, {knots}, {t_max}."
            )
        self.directions = directions
        self.seed = seed
        self.calls = 0
        t = torch.linspace(0.0, t_max, knots)  # (J,)
        trapezoid = torch.full((knots,), t_max / (knots - 1))
        trapezoid[[0, -1]] /= 2
        self.register_buffer("t", t, persistent=False)
        self.register_buffer("target", torch.exp(-0.5 * t**2), persistent=False)  # (J,) N(0,1) char. fn.
        self.register_buffer("weights", trapezoid * torch.exp(-0.5 * t**2), persistent=False)  # (J,)

    def sample_directions(self, dim: int, call: int) -> Tensor:
        """(dim, M) unit directions for call number ``call`` (deterministic in seed and call)."""
        generator = torch.Generator(device="cpu").manual_seed(self.seed * _SEED_STRIDE + call)
        a = torch.randn(dim, self.directions, generator=generator)  # (D, M)
        return a / a.norm(dim=0, keepdim=True)

    def forward(self, z: Tensor) -> Tensor:
        """z: (..., N, D) with N the (local) batch axis; returns the scalar statistic.

        Each call in training mode advances the counter (new directions); eval mode reuses the last set.
        """
        if z.ndim < 2:
            raise ValueError(f"SIGReg expects latents of shape (..., N, D), got {tuple(z.shape)}.")
        call = self.calls
        if self.training:
            self.calls += 1
        a = self.sample_directions(z.shape[-1], call).to(device=z.device, dtype=z.dtype)  # (D, M)
        h = z @ a  # (..., N, M)
        th = h.unsqueeze(-1) * self.t.to(z.dtype)  # (..., N, M, J)
        cos_sum = _global_sum(th.cos().sum(dim=-3))  # (..., M, J)
        sin_sum = _global_sum(th.sin().sum(dim=-3))  # (..., M, J)
        n = _global_sum(torch.tensor(float(z.shape[-2]), device=z.device, dtype=z.dtype))  # global N
        err = (cos_sum / n - self.target) ** 2 + (sin_sum / n) ** 2  # (..., M, J)
        statistic = n * (err * self.weights).sum(dim=-1)  # (..., M)
        return statistic.mean()
