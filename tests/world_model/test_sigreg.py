"""SIGReg: small for Gaussian latents, large for collapsed or shifted ones; identical on every rank."""

import os
import socket
import subprocess
import sys

import pytest
import torch

from lerobot_contactguard.world_model.sigreg import SIGReg

DIM, N = 32, 512


def _value(z: torch.Tensor, seed: int = 0) -> float:
    return SIGReg(directions=256, seed=seed).eval()(z).item()


def test_small_for_gaussian_large_for_collapsed_and_shifted():
    gen = torch.Generator().manual_seed(0)
    gaussian = torch.randn(N, DIM, generator=gen)
    collapsed = torch.randn(N, 1, generator=gen).expand(N, DIM).contiguous()  # rank-1 latents
    constant = torch.zeros(N, DIM)
    shifted = gaussian + 1.5
    squeezed = 0.2 * gaussian
    small = _value(gaussian)
    assert small < 1.0
    for name, z in {
        "collapsed": collapsed,
        "constant": constant,
        "shifted": shifted,
        "squeezed": squeezed,
    }.items():
        assert _value(z) > 20 * small, name


def test_directions_follow_seed_and_call_counter():
    a, b = SIGReg(directions=16, seed=3), SIGReg(directions=16, seed=3)
    torch.testing.assert_close(a.sample_directions(8, 5), b.sample_directions(8, 5))
    assert not torch.allclose(a.sample_directions(8, 5), a.sample_directions(8, 6))
    assert not torch.allclose(
        a.sample_directions(8, 5), SIGReg(directions=16, seed=4).sample_directions(8, 5)
    )
    torch.testing.assert_close(a.sample_directions(8, 0).norm(dim=0), torch.ones(16))
    z = torch.randn(64, 8)
    a.train()
    first, second = a(z), a(z)
    assert a.calls == 2 and first != second  # new directions per training call
    a.eval()
    assert a(z) == a(z) and a.calls == 2


def test_leading_axes_are_averaged():
    z = torch.randn(3, 128, 16)
    reg = SIGReg(directions=32).eval()
    torch.testing.assert_close(reg(z), torch.stack([reg(z[i]) for i in range(3)]).mean())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


RANKS = """
import os, sys
import torch, torch.distributed as dist, torch.multiprocessing as mp
from lerobot_contactguard.world_model.sigreg import SIGReg

def rank_main(rank, world, port, out_dir):
    torch.set_num_threads(1)  # forked child: keep OpenMP out of it
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        reg = SIGReg(directions=64, seed=7).train()
        z = torch.load(f"{out_dir}/z_full.pt").chunk(world)[rank].clone().requires_grad_(True)
        value = reg(z)
        value.backward()
        torch.save({"value": value.detach(), "grad": z.grad, "calls": reg.calls}, f"{out_dir}/rank{rank}.pt")
    finally:
        dist.destroy_process_group()

if __name__ == "__main__":
    world, port, out_dir = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    mp.start_processes(rank_main, args=(world, port, out_dir), nprocs=world, start_method="fork")
"""
"""Two gloo ranks forked from a fresh interpreter (forking this test process is refused once an earlier test
has run autograd's threads; spawning children that re-import lerobot takes about a minute)."""


def test_two_gloo_ranks_equal_the_single_process_global_batch(tmp_path):
    torch.manual_seed(0)
    z_full = torch.randn(96, 16) * 0.7 + 0.2
    world = 2
    torch.save(z_full, tmp_path / "z_full.pt")
    (tmp_path / "ranks.py").write_text(RANKS)
    args = [sys.executable, str(tmp_path / "ranks.py"), str(world), str(_free_port()), str(tmp_path)]
    subprocess.run(args, check=True, timeout=300, env=os.environ | {"OMP_NUM_THREADS": "1"})

    single = z_full.clone().requires_grad_(True)
    expected = SIGReg(directions=64, seed=7).train()(single)
    expected.backward()
    local_only = SIGReg(directions=64, seed=7).train()(z_full.chunk(world)[0])
    assert not torch.allclose(local_only, expected)  # the test can tell global from local statistics
    for rank in range(world):
        result = torch.load(tmp_path / f"rank{rank}.pt")
        torch.testing.assert_close(result["value"], expected.detach(), rtol=1e-5, atol=1e-6)
        assert result["calls"] == 1
        # The differentiable all_reduce sums gradients over ranks: each rank holds world x the global
        # gradient of its slice, which DDP's averaging turns back into the global gradient.
        grad = result["grad"] / world
        torch.testing.assert_close(grad, single.grad.chunk(world)[rank], rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("bad", [torch.randn(5), torch.tensor(1.0)])
def test_rejects_latents_without_batch_axis(bad):
    with pytest.raises(ValueError, match=r"SIGReg expects latents of shape \(\.\.\., N, D\)"):
        SIGReg(directions=4)(bad)
