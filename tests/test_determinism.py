"""A sample is a pure function of (seed, split, index): across calls, processes and worker counts."""

import subprocess
import sys

from helpers import digest

from mapworld.data.datamodule import DrivingDataModule, WorldSource
from mapworld.data.world import EmbeddedWorld, WorldConfig, split_identity

CODE = """
import sys
sys.path.insert(0, 'tests')
from helpers import digest
from mapworld.data.world import EmbeddedWorld
w = EmbeddedWorld(profile='tiny')
print(digest(w.sample('val', 7)), digest(w.sample('train', 3)))
"""


def test_same_sample_in_another_process_and_call_order(tiny_world):
    fresh = EmbeddedWorld(WorldConfig(), "tiny")
    here = f"{digest(fresh.sample('val', 7))} {digest(fresh.sample('train', 3))}"
    fresh.sample("val", 2)  # visiting other samples first changes nothing
    assert digest(fresh.sample("val", 7)) == here.split()[0]
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, check=True).stdout.strip()
    assert out == here


def test_seed_changes_samples():
    a = EmbeddedWorld(WorldConfig(seed=0), "tiny").sample("val", 0)
    b = EmbeddedWorld(WorldConfig(seed=1), "tiny").sample("val", 0)
    assert digest(a) != digest(b) and a["meta"]["token"] != b["meta"]["token"]


def test_batches_identical_for_any_worker_count():
    config = WorldConfig(train_size=8, val_size=4)
    batches = []
    for workers in (0, 2):
        dm = DrivingDataModule(WorldSource(config, "tiny"), batch_size=4, num_workers=workers, seed=3)
        batches.append([digest(b) for b in dm.train_dataloader()] + [digest(b) for b in dm.val_dataloader()])
    assert batches[0] == batches[1]
    dm = DrivingDataModule(WorldSource(config, "tiny"), batch_size=4, seed=4)
    assert [digest(b) for b in dm.train_dataloader()] != batches[0][:2]  # the seed sets the order
    shuffled = next(iter(DrivingDataModule(WorldSource(config, "tiny"), batch_size=8, seed=3).train_dataloader()))
    world = EmbeddedWorld(config, "tiny")
    in_order = [world.sample("train", i)["meta"]["token"] for i in range(8)]
    assert sorted(shuffled["meta"]["token"]) == sorted(in_order) and shuffled["meta"]["token"] != in_order


def test_splits_are_disjoint_and_identified():
    world = EmbeddedWorld(WorldConfig(), "tiny")
    tokens = {s: {world.sample(s, i)["meta"]["token"] for i in range(20)} for s in ("train", "val", "test", "ood")}
    futures = {s: {world.sample(s, i)["scene"]["expert_future"].tobytes() for i in range(20)}
               for s in ("train", "val", "test")}
    names = list(tokens)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not tokens[a] & tokens[b], f"{a} and {b} share tokens"
    assert not (futures["train"] & futures["val"]) and not (futures["val"] & futures["test"])
    c = WorldConfig()
    ids = {split_identity(c, s, "tiny") for s in ("train", "val", "test", "ood")}
    assert len(ids) == 4
    assert split_identity(c, "val", "tiny") != split_identity(WorldConfig(val_size=10), "val", "tiny")
    assert split_identity(c, "val", "tiny") != split_identity(WorldConfig(seed=1), "val", "tiny")
    assert split_identity(c, "val", "tiny") != split_identity(c, "val", "paper")
    assert split_identity(c, "val", "tiny") == split_identity(WorldConfig(), "val", "tiny")
    # the other splits' sizes do not change which samples a split holds
    assert split_identity(c, "test", "tiny") == split_identity(WorldConfig(train_size=5760), "test", "tiny")
