"""One LightningDataModule for every planner of the zoo; the data source is chosen by config.

``DrivingDataModule(source=WorldSource(...))`` serves the embedded world (the default);
the NAVSIM source plugs in through the same :class:`DataSource` interface.
"""

from __future__ import annotations

import multiprocessing as mp

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .cache import CachedDataset, CacheSpec, read_index
from .contract import ContractError, Dims, collate, to_torch, validate
from .source import DataSource, is_training_split
from .world.config import WorldConfig, split_identity
from .world.generator import EmbeddedWorld

EVALUATION_GROUPS = ("features", "targets", "scene", "meta")  # an evaluation split's cache: what scoring reads too


class WorldDataset(Dataset):
    """Samples of one split of the embedded world, validated against the contract."""

    def __init__(self, config: WorldConfig, profile: str, split: str, sensors: bool = False,
                 future_sensors: bool = False):
        self.world = EmbeddedWorld(config, profile, sensors=sensors, future_sensors=future_sensors)
        self.split = split
        self.evaluation = not is_training_split(split)
        self.sensors, self.future_sensors = self.world.sensors, future_sensors
        self.dims = Dims.of(self.world.profile, config.k_gt, len(config.future_bev_horizons), config.max_agents)
        self._len = config.size(split)

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self._len:
            raise IndexError(f"index {index} out of range for split {self.split!r} of size {self._len}")
        sample = self.world.sample(self.split, int(index))
        try:
            validate(sample, self.dims, evaluation=self.evaluation, sensors=self.sensors,
                     future_sensors=self.future_sensors)
        except ContractError as err:
            raise ContractError(f"sample {self.split}[{index}] ({sample['meta'].get('token')}): {err}") from None
        return to_torch(sample)


class WorldSource(DataSource):
    """The embedded procedural world (docs/world.md), generated on the fly or read from caches.

    ``sensors`` adds camera and LiDAR features (docs/sensors.md), ``future_sensors`` those of
    the frame 0.5 s later. ``cache`` maps split names to directories written by
    ``mapworld data cache``; a cache built for another configuration is refused.
    """

    def __init__(self, world: WorldConfig | None = None, profile: str = "default", sensors: bool = False,
                 future_sensors: bool = False, cache: dict[str, str] | None = None):
        self.world = world or WorldConfig()
        self.generator = EmbeddedWorld(self.world, profile, sensors, future_sensors)  # fails fast on bad input
        self.profile = profile
        self.sensors, self.future_sensors = self.generator.sensors, future_sensors
        self.cache = dict(cache or {})
        for split in self.cache:
            self.world.size(split)

    def cache_spec(self, split: str, groups: tuple[str, ...] | None = None, shard_size: int = 256) -> CacheSpec:
        """The spec of ``split``'s cache; by default a training split keeps what training reads (features,
        targets, meta) and an evaluation split also the ``scene`` it is scored on."""
        if groups is None:
            groups = ("features", "targets", "meta") if is_training_split(split) else EVALUATION_GROUPS
        return CacheSpec(identity=self.identity(split), split=split, profile=self.profile, sensors=self.sensors,
                         future_sensors=self.future_sensors, groups=tuple(groups), size=self.world.size(split),
                         shard_size=shard_size)

    def dataset(self, split: str) -> Dataset:
        if split in self.cache:
            dims = Dims.of(self.generator.profile, self.world.k_gt, len(self.world.future_bev_horizons),
                           self.world.max_agents)
            return CachedDataset(self.cache[split], self.cache_spec(split), dims)
        return WorldDataset(self.world, self.profile, split, self.sensors, self.future_sensors)

    def identity(self, split: str) -> str:
        return split_identity(self.world, split, self.profile)

    def scoring_dataset(self, split: str) -> Dataset:
        """The split's cache where it holds the ``scene``; otherwise generated without rendering (the
        ``scene`` does not depend on the sensors)."""
        if split in self.cache and "scene" in read_index(self.cache[split])["spec"]["groups"]:
            return self.dataset(split)
        return WorldDataset(self.world, self.profile, split)

    def expert_trajectories(self, split: str, workers: int = 1) -> np.ndarray:
        """Simulated without rendering (:meth:`EmbeddedWorld.expert_trajectory`); ``workers`` processes."""
        if split in self.cache:
            return super().expert_trajectories(split, workers)
        indices = range(self.world.size(split))
        if workers > 1:
            with mp.get_context("fork").Pool(workers, initializer=_init_trajectory_worker,
                                             initargs=(self.world, self.profile)) as pool:
                rows = pool.map(_trajectory_in_worker, [(split, i) for i in indices], chunksize=64)
        else:
            world = EmbeddedWorld(self.world, self.profile)
            rows = [world.expert_trajectory(split, i) for i in indices]
        return np.stack(rows) if rows else np.zeros((0, 8, 3), np.float32)


def _init_trajectory_worker(config: WorldConfig, profile: str) -> None:
    _trajectory_in_worker.world = EmbeddedWorld(config, profile)


def _trajectory_in_worker(job: tuple[str, int]) -> np.ndarray:
    return _trajectory_in_worker.world.expert_trajectory(*job)


class EpochPermutation(torch.utils.data.Sampler):
    """Training order: a permutation drawn from ``(seed, epoch)``, resumable mid-epoch.

    ``skip`` drops the first indices of the current epoch (set from a checkpoint), so a run
    resumed mid-epoch sees exactly the samples an uninterrupted run would.
    """

    def __init__(self, size: int, seed: int):
        self.size, self.seed, self.epoch, self.skip = size, seed, 0, 0

    def set_epoch(self, epoch: int) -> None:  # Lightning calls this before every epoch
        self.epoch = epoch

    def __len__(self) -> int:
        return self.size

    def __iter__(self):
        order = torch.randperm(self.size, generator=torch.Generator().manual_seed(self.seed * 100_003 + self.epoch))
        skip, self.skip = self.skip, 0
        return iter(order[skip:].tolist())


class ShardedEpochSampler(torch.utils.data.DistributedSampler):
    """Training order under DDP over a feature cache: each rank reads only its own shards.

    Every epoch the shards are permuted from ``(seed, epoch)`` and dealt round-robin to the
    ranks; each rank permutes the samples of its shards. Ranks must yield equally many
    samples: each yields ceil(shards / ranks) shards' worth, repeating its own first samples
    where it was dealt fewer (as DistributedSampler pads), so every sample is seen each epoch
    and at most one shard per rank is repeated. Being a DistributedSampler, Lightning leaves it in
    place. ``skip`` resumes mid-epoch as :class:`EpochPermutation`'s does.
    """

    def __init__(self, shard_ranges: list[tuple[int, int]], seed: int, num_replicas: int, rank: int):
        self.shard_ranges = [(int(a), int(n)) for a, n in shard_ranges]
        self.size = sum(n for _, n in self.shard_ranges)
        self.num_replicas, self.rank, self.seed, self.epoch, self.skip = num_replicas, rank, seed, 0, 0
        self.shuffle, self.drop_last = True, False
        # the most any rank can be dealt (ceil(shards / ranks) full shards), the same every epoch
        self.num_samples = -(-len(self.shard_ranges) // num_replicas) * max((n for _, n in self.shard_ranges), default=0)
        self.total_size = self.num_samples * num_replicas

    def __len__(self) -> int:
        return self.num_samples

    def own_shards(self) -> list[int]:
        g = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        order = torch.randperm(len(self.shard_ranges), generator=g).tolist()
        return order[self.rank::self.num_replicas]

    def __iter__(self):
        g = torch.Generator().manual_seed((self.seed * 100_003 + self.epoch) * 64 + self.rank + 1)
        mine = [i for s in self.own_shards() for i in range(self.shard_ranges[s][0], sum(self.shard_ranges[s]))]
        order = [mine[j] for j in torch.randperm(len(mine), generator=g).tolist()] if mine else []
        while order and len(order) < self.num_samples:
            order += order[: self.num_samples - len(order)]
        skip, self.skip = self.skip, 0
        return iter(order[skip:self.num_samples])


class ResumableLoader(DataLoader):
    """A DataLoader whose position in the epoch is saved in checkpoints (Lightning calls
    ``state_dict`` / ``load_state_dict`` on loaders that have them)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._yielded = 0

    def __iter__(self):
        self._yielded = self.sampler.skip // self.batch_size if hasattr(self.sampler, "skip") else 0
        for batch in super().__iter__():
            self._yielded += 1
            yield batch

    def state_dict(self) -> dict:
        epoch = getattr(self.sampler, "epoch", 0)
        return {"epoch": epoch, "samples": self._yielded * self.batch_size}

    def load_state_dict(self, state: dict) -> None:
        if hasattr(self.sampler, "skip"):
            self.sampler.epoch, self.sampler.skip = int(state["epoch"]), int(state["samples"])


def _worker_init(_: int) -> None:
    # samples do not depend on worker seeds; keep each worker on one thread (OpenCV already is:
    # mapworld.core.raster sets it at import, since its pool does not survive fork)
    torch.set_num_threads(1)


class DrivingDataModule(L.LightningDataModule):
    """Batches of contract samples for fit / validate / test / predict.

    Sample i of a split never depends on the worker count; the training order is a
    permutation drawn from ``seed`` (and the epoch), so a run is reproducible.
    """

    def __init__(self, source: DataSource | None = None, batch_size: int = 16, num_workers: int = 0,
                 pin_memory: bool | None = None, seed: int = 0, train_split: str = "train",
                 val_split: str = "val", test_split: str = "test"):
        super().__init__()
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size}: expected >= 1")
        if num_workers < 0:
            raise ValueError(f"num_workers={num_workers}: expected >= 0")
        self.source = source or WorldSource()
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else pin_memory
        self.seed = seed
        self.splits = {"train": train_split, "val": val_split, "test": test_split}
        self._datasets: dict[str, Dataset] = {}

    def dataset(self, stage: str) -> Dataset:
        split = self.splits[stage]
        if split not in self._datasets:
            self._datasets[split] = self.source.dataset(split)
        return self._datasets[split]

    def _loader(self, stage: str, shuffle: bool) -> DataLoader:
        dataset = self.dataset(stage)
        sampler = None
        distributed = torch.distributed.is_available() and torch.distributed.is_initialized() \
            and torch.distributed.get_world_size() > 1
        if shuffle and distributed and hasattr(dataset, "shard_ranges"):
            sampler = ShardedEpochSampler(dataset.shard_ranges(), self.seed, torch.distributed.get_world_size(),
                                          torch.distributed.get_rank())
        elif shuffle:
            sampler = EpochPermutation(len(dataset), self.seed)
        elif distributed:
            # evaluation shards without padding, so no scene is scored twice (Lightning's
            # DistributedSampler would repeat samples to even out the ranks); Lightning leaves a
            # DistributedSampler subclass in place
            from lightning.pytorch.overrides.distributed import UnrepeatedDistributedSampler

            sampler = UnrepeatedDistributedSampler(dataset, shuffle=False)
        return ResumableLoader(
            dataset, batch_size=self.batch_size, sampler=sampler,
            num_workers=self.num_workers, pin_memory=self.pin_memory, collate_fn=collate,
            worker_init_fn=_worker_init, persistent_workers=self.num_workers > 0, drop_last=False,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)
