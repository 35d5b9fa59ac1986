"""GPU checks: run with `pytest -m gpu` on a machine with CUDA (they fail, never skip, without one)."""

from __future__ import annotations

import numpy as np
import pytest

from games.registry import make_game


@pytest.mark.gpu
@pytest.mark.parametrize("name", ["intersection", "narrow_road"])
def test_game_maths_on_cuda_equals_cpu(name):
    import torch

    assert torch.cuda.is_available(), "selected with -m gpu but no CUDA device is present"
    game = make_game(name)
    rng = np.random.default_rng(0)
    box = game.domain("hj")
    x = torch.tensor(np.asarray(box.lower) + rng.random((256, game.state_dim)) * np.ptp([box.lower, box.upper], 0))
    p = torch.tensor(rng.normal(0, 5, (256, 2, game.state_dim)))
    cpu = game.hamiltonian(x, p, game.controls(p))
    gpu = game.hamiltonian(x.cuda(), p.cuda(), game.controls(p.cuda())).cpu()
    torch.testing.assert_close(gpu, cpu)
