"""Torch helpers shared by the estimators: device choice, seeding, batches from arrays or memmaps,
the memory a fit needs, and its epochs' progress bar."""

from __future__ import annotations

import sys

import numpy as np
import torch

from ..errors import ModelTooLargeError


def resolve_device(device: str) -> torch.device:
    """``"auto"``: CUDA when present, else CPU; otherwise the named device."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda[:N]', got {device!r}") from None


def make_generator(random_state, device: torch.device) -> tuple[np.random.Generator, torch.Generator]:
    """NumPy and torch generators drawn from ``random_state`` (None, int or Generator)."""
    if isinstance(random_state, np.random.Generator):
        rng = random_state
    elif isinstance(random_state, np.random.RandomState):
        rng = np.random.default_rng(random_state.randint(0, 2**31 - 1))
    else:
        rng = np.random.default_rng(random_state)
    gen = torch.Generator(device=device)
    gen.manual_seed(int(rng.integers(0, 2**63 - 1)))
    return rng, gen


class Batches:
    """Minibatches of rows of X (ndarray or memmap, never loaded whole) as float32 tensors.

    ``transform`` (optional) maps a float32 numpy block before it is moved to the device
    (the estimators' standardisation).
    """

    def __init__(self, X, device, transform=None, in_memory_limit: int = 1 << 30):
        self.X = X
        self.device = device
        self.transform = transform
        self.n = X.shape[0]
        self._tensor = None
        if not isinstance(X, np.memmap) and X.nbytes <= in_memory_limit:
            block = np.asarray(X, dtype=np.float32)
            if transform is not None:
                block = transform(block)
            block = np.ascontiguousarray(block, dtype=np.float32)
            if not block.flags.writeable:  # torch refuses to share read-only memory silently
                block = block.copy()
            self._tensor = torch.from_numpy(block).to(device)  # on the CPU: X itself, no copy

    def take(self, idx: np.ndarray, out: torch.Tensor | None = None) -> torch.Tensor:
        """Rows ``idx`` as a float32 tensor, written into ``out`` (len(idx), d) when given."""
        if self._tensor is not None:
            index = torch.from_numpy(np.ascontiguousarray(idx, dtype=np.int64)).to(self.device)
            if out is None:
                return self._tensor[index]
            return torch.index_select(self._tensor, 0, index, out=out)
        order = np.argsort(idx)  # sorted reads are sequential on disk
        block = np.asarray(self.X[idx[order]], dtype=np.float32)
        block = block[np.argsort(order)]
        if self.transform is not None:
            block = self.transform(block)
        tensor = torch.from_numpy(np.ascontiguousarray(block, dtype=np.float32))
        return tensor.to(self.device) if out is None else out.copy_(tensor)

    def epoch(self, batch_size: int, rng: np.random.Generator, replacement: bool = False, rows=None):
        """Index arrays of one epoch: a shuffle, or n/batch draws with replacement (gdbn);
        over ``rows`` only (an index array) when given."""
        n = self.n if rows is None else len(rows)
        n_batches = max(1, int(np.ceil(n / batch_size)))
        if replacement:
            for _ in range(n_batches):
                draw = rng.integers(0, n, size=min(batch_size, n))
                yield draw if rows is None else rows[draw]
        else:
            perm = rng.permutation(n)
            if rows is not None:
                perm = np.asarray(rows)[perm]
            for b in range(n_batches):
                yield perm[b * batch_size:(b + 1) * batch_size]

    def chunks(self, size: int = 4096):
        for start in range(0, self.n, size):
            yield self.take(np.arange(start, min(self.n, start + size)))


def streaming_moments(X, chunk: int = 65536, transform=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-feature mean, std, min and max of X (of ``transform(X)``, applied block by block) in
    one chunked pass (float64 sums)."""
    n, d = X.shape
    total = np.zeros(d)
    total_sq = np.zeros(d)
    lo = np.full(d, np.inf)
    hi = np.full(d, -np.inf)
    for start in range(0, n, chunk):
        block = np.asarray(X[start:start + chunk], dtype=np.float64)
        if transform is not None:
            block = transform(block)
        total += block.sum(axis=0)
        total_sq += (block * block).sum(axis=0)
        lo = np.minimum(lo, block.min(axis=0))
        hi = np.maximum(hi, block.max(axis=0))
    mean = total / n
    var = np.maximum(total_sq / n - mean * mean, 0.0)
    return mean, np.sqrt(var), lo, hi


class TorchStateMixin:
    """Shared by the torch-backed estimators: seeded runs are deterministic, and live tensors,
    generators and devices (listed in ``_TRANSIENT``) are left out of pickles and clones."""

    _TRANSIENT: tuple[str, ...] = ()

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.non_deterministic = self.random_state is None
        return tags

    def __getstate__(self):
        state = self.__dict__.copy()
        for key in self._TRANSIENT:
            state.pop(key, None)
        return state


# float32 copies of every weight a fit holds at once: the weights, their gradients and momentum, and
# the RBM's previous weights and its update while a layer is pre-trained
TRAINING_COPIES = 4


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), None where unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(n_features: int, sizes, n_classes: int, available: int | None = None) -> None:
    """Refuse, before any work, a network whose weights and training state exceed the memory
    available (``available`` bytes; default: the machine's)."""
    widths = [int(n_features), *map(int, sizes), int(n_classes)]
    n_weights = sum(a * b for a, b in zip(widths[:-1], widths[1:], strict=True))
    need = TRAINING_COPIES * 4 * n_weights
    available = available_memory() if available is None else available
    if available is not None and need > available:
        raise ModelTooLargeError(f"hidden layers {tuple(int(s) for s in sizes)} on {n_features} inputs hold "
                                 f"{n_weights:,} weights: about {need / 2**30:.1f} GiB to train, and "
                                 f"{available / 2**30:.1f} GiB are available; use narrower layers")


class NoProgress:
    def update(self, n):
        pass

    def write(self, text, file=None):
        print(text, file=file or sys.stdout)

    def close(self):
        pass


def epoch_progress(total, verbose, desc="fine-tuning"):
    """A bar with rate and ETA on stderr (verbose >= 1), or nothing."""
    if not verbose:
        return NoProgress()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="epoch", file=sys.stderr, leave=False)
