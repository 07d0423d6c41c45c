"""Global batches cut the same way whatever the number of devices.

Each epoch is one seeded permutation of the training frames, cut into global batches of B. Global batch s
is split into world x accumulation contiguous blocks of B / (world x accumulation) samples; rank r's k-th
pass of step s reads block r x accumulation + k. So:

- the samples of one optimizer step are the same for 1, 2 or 8 devices and any accumulation, and with every
  loss a per-sample mean (all of ours are), averaging the passes' gradients (Lightning) and the ranks'
  (DDP's all-reduce) gives the one-device gradient of the global batch, to float tolerance;
- neighbouring samples 2i, 2i+1 of a global batch stay in one block when blocks are even, so Stage 1's
  in-batch pairs (b, b^1) are the same pairs on any number of devices.

Lightning would otherwise replace the sampler with a DistributedSampler (which deals samples round-robin
and so changes the pairs); the trainer is built with use_distributed_sampler=False.

Where an iteration starts is read from the training's own position (`passes_done`: optimizer steps x
accumulation so far) when the iteration starts: the epoch is passes_done // len(sampler), and the epoch is
entered passes_done % len(sampler) passes in. Neither can come from Lightning's hooks: Lightning calls
set_epoch on a loader's sampler and on its batch sampler's `.sampler`, never on a batch sampler itself, and it
creates the first iterator (with loader workers, that also draws the first batches) before on_train_start.
Each sample's random draws (augmentation) are seeded by (seed, epoch, index) through SeededSamples, not by
the loader worker's stream: so a stage resumed from a mid-epoch checkpoint reads exactly the samples, with
exactly the draws, an uninterrupted run reads, with or without loader workers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from vista_exp.distributed import BatchPlan


class GlobalBatchSampler(Sampler[list[int]]):
    """Yields this rank's per-device batches (lists of dataset indices), `plan.accumulation` per step.

    n: dataset length; the last incomplete global batch of an epoch is dropped (as drop_last=True).
    passes_done: () -> the per-device batches training has consumed so far (global step x accumulation), read
    when an iteration starts; it picks the epoch and the pass to start from. None: always epoch 0's start."""

    def __init__(self, n: int, plan: BatchPlan, rank: int, seed: int, passes_done: Callable[[], int] | None = None):
        if not 0 <= rank < plan.world:
            raise ValueError(f"rank {rank} is outside a world of {plan.world}")
        self.n, self.plan, self.rank, self.seed = int(n), plan, int(rank), int(seed)
        self.passes_done = passes_done or (lambda: 0)

    def __len__(self) -> int:
        return (self.n // self.plan.global_batch) * self.plan.accumulation

    def position(self) -> tuple[int, int]:
        """(epoch, passes of it already done) where the next iteration starts."""
        return divmod(int(self.passes_done()), len(self))

    def __iter__(self) -> Iterator[list[int]]:
        epoch, skip = self.position()
        g = torch.Generator().manual_seed(self.seed + epoch)
        order = torch.randperm(self.n, generator=g).tolist()
        B, b, k = self.plan.global_batch, self.plan.per_device, self.plan.accumulation
        base = epoch * self.n
        passes = 0
        for start in range(0, self.n - B + 1, B):
            for step in range(k):
                passes += 1
                if passes <= skip:
                    continue
                block = start + (self.rank * k + step) * b
                yield [base + i for i in order[block : block + b]]


class SeededSamples(Dataset):
    """A training dataset read by sample key (epoch * n + index, from GlobalBatchSampler): each sample's
    random draws come from torch's generator seeded by (seed, epoch, index), whatever process, worker or
    position reads it; the caller's own random stream is left as it was."""

    def __init__(self, dataset: Dataset, seed: int):
        self.dataset, self.seed, self.n = dataset, int(seed), len(dataset)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, key: int):
        epoch, index = divmod(int(key), self.n)
        seed = int(np.random.SeedSequence([self.seed, epoch, index]).generate_state(1, np.uint64)[0] >> 1)
        with torch.random.fork_rng(devices=[]):
            # the CPU generator alone (all that fork_rng saves and the samples draw from): torch.manual_seed would
            # also queue a lazy CUDA seeding with a formatted stack trace, a third of a loader worker's time
            torch.default_generator.manual_seed(seed)
            return self.dataset[index]


def rank_share(indices: list[int], rank: int, world: int) -> list[int]:
    """Validation: rank r evaluates the r-th of `world` contiguous parts of `indices` (each sample once over all
    ranks; contiguous, so Stage 1's validation pairs are those of one device except at the parts' edges)."""
    size, extra = divmod(len(indices), world)
    start = rank * size + min(rank, extra)
    return indices[start : start + size + (rank < extra)]
