"""P×K identity sampler: every batch holds P identities with K images each (needed by batch-hard triplet).

Deterministic: the batches of epoch ``e`` depend only on ``(seed, e)``. Each batch element is a
``(sample_index, draw_id)`` pair; ``draw_id`` is unique within the epoch and seeds that element's augmentation
(:class:`reidmot.reid.datasets.ReIDImageDataset`), so results do not depend on the number of data-loader workers.
Under DistributedDataParallel, rank ``r`` of ``world_size`` takes batches ``r, r + world_size, …`` of the same
global sequence (all ranks run the same number of steps).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np


class PKBatchSampler:
    """Batches of ``P = batch_size // K`` identities × ``K = num_instances`` samples.

    Identities with fewer than K samples are drawn with replacement. One epoch visits every identity about
    ``max(1, n_i // K)`` times (Torchreid's ``RandomIdentitySampler`` convention); ``max_batches`` caps the
    epoch length (quick experiments).
    """

    def __init__(
        self,
        labels,
        batch_size: int = 32,
        num_instances: int = 4,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        max_batches: int | None = None,
    ):
        if num_instances < 2:
            raise ValueError(f"num_instances (K) must be >= 2 for the triplet loss, got {num_instances}")
        if batch_size % num_instances or batch_size < 2 * num_instances:
            raise ValueError(f"batch_size ({batch_size}) must be a multiple of K ({num_instances}) with P >= 2")
        self.labels = np.asarray(labels, dtype=np.int64)
        self.k = int(num_instances)
        self.p = batch_size // num_instances
        self.seed, self.rank, self.world_size = int(seed), int(rank), int(world_size)
        self.max_batches = max_batches
        groups: dict[int, list[int]] = defaultdict(list)
        for i, y in enumerate(self.labels):
            groups[int(y)].append(i)
        self.groups = {k: np.asarray(v) for k, v in sorted(groups.items())}
        if len(self.groups) < self.p:
            raise ValueError(
                f"need at least P={self.p} identities for batch {batch_size} (K={self.k}), "
                f"the training set has {len(self.groups)}"
            )
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _global_batches(self) -> list[list[tuple[int, int]]]:
        if getattr(self, "_cache", (None,))[0] == self.epoch:
            return self._cache[1]
        batches = self._make_batches()
        self._cache = (self.epoch, batches)
        return batches

    def _make_batches(self) -> list[list[tuple[int, int]]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        chunks = []  # (pid, K indices)
        for idx in self.groups.values():
            idx = rng.permutation(idx) if len(idx) >= self.k else rng.choice(idx, size=self.k, replace=True)
            for j in range(max(1, len(idx) // self.k)):
                chunks.append(idx[j * self.k : (j + 1) * self.k])
        # P chunks of distinct identities per batch: shuffle and greedily fill
        order = rng.permutation(len(chunks))
        pid_of = [int(self.labels[c[0]]) for c in chunks]
        pending = list(order)
        batches, draw = [], 0
        while True:
            used, batch_chunks, rest = set(), [], []
            for ci in pending:
                if len(batch_chunks) < self.p and pid_of[ci] not in used:
                    used.add(pid_of[ci])
                    batch_chunks.append(ci)
                else:
                    rest.append(ci)
            if len(batch_chunks) < self.p:
                break
            batch = []
            for ci in batch_chunks:
                for i in chunks[ci]:
                    batch.append((int(i), draw))
                    draw += 1
            batches.append(batch)
            pending = rest
        return batches

    def __iter__(self):
        batches = self._global_batches()
        n = len(self) * self.world_size
        yield from batches[self.rank : n : self.world_size]

    def __len__(self) -> int:
        n = len(self._global_batches()) // self.world_size
        return min(n, self.max_batches) if self.max_batches else n
