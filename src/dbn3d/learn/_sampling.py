"""Bernoulli sampling for the RBMs' Gibbs steps: a counter-based generator on the CPU.

``torch.rand`` on the CPU draws from a Mersenne Twister at about 2.7 ns a number: at batch 64
and 600 hidden units, a fifth of a CD-1 step's matrix-product time. Here each uniform is the
SplitMix64 output (Steele, Lea and Flood 2014, "Fast splittable pseudorandom number
generators", OOPSLA) of its own counter ``seed + i``: the standard SplitMix64 sequence, which
passes BigCrush, computed in any order, so the draws do not depend on the number of threads.
The kernel is serial on purpose: it runs at ~0.3 ns a number, faster than waking a second
thread pool next to torch's OpenMP threads (measured: a parallel kernel after a torch matmul
cost more than the serial one).
"""

from __future__ import annotations

import numba as nb
import numpy as np
import torch

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_TO_UNIT = np.float32(2.0**-24)


@nb.njit(cache=True, nogil=True, fastmath=True)
def _bernoulli_kernel(p, out, seed):
    """out[i] = 1.0 if u_i < p[i] else 0.0, u_i the 24-bit uniform of counter seed + i
    (p and out flat float32 arrays)."""
    for i in range(p.shape[0]):
        z = (seed + np.uint64(i)) * _GAMMA
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        z = z ^ (z >> np.uint64(31))
        u = np.float32(z >> np.uint64(40)) * _TO_UNIT
        out[i] = np.float32(1.0) if u < p[i] else np.float32(0.0)


class BernoulliSampler:
    """Draws h ~ Bernoulli(p) into a preallocated tensor; reproducible from one seed.

    Parameters
    ----------
    seed : int
        Start of the counter (drawn from the estimator's generator).
    generator : torch.Generator
        Used instead on devices other than the CPU (``torch.rand``).
    """

    def __init__(self, seed: int, generator: torch.Generator):
        self.counter = int(seed) % 2**64
        self.generator = generator

    def sample(self, p: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """Bernoulli(p) draws into ``out`` (same shape, float32, contiguous); returns ``out``."""
        if p.device.type == "cpu" and p.is_contiguous() and out.is_contiguous() and p.dtype == torch.float32:
            _bernoulli_kernel(p.view(-1).numpy(), out.view(-1).numpy(), np.uint64(self.counter))
            self.counter = (self.counter + p.numel()) % 2**64
            return out
        u = torch.rand(p.shape, generator=self.generator, device=p.device)
        return out.copy_(u < p)
