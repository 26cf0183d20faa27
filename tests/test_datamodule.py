"""The shared data module: batches follow the contract; a bad sample is never yielded silently."""

import numpy as np
import pytest

from mapworld.data.contract import ContractError, Dims, validate
from mapworld.data.datamodule import DrivingDataModule, WorldSource
from mapworld.data.world import WorldConfig

CONFIG = WorldConfig(train_size=6, val_size=4, test_size=2, ood_size=2)


def test_loaders_yield_contract_batches():
    dm = DrivingDataModule(WorldSource(CONFIG, "tiny"), batch_size=4)
    dims = Dims(H=32, W=64)
    train = list(dm.train_dataloader())
    assert [len(b["meta"]["token"]) for b in train] == [4, 2]  # no sample dropped
    validate(train[0], dims, evaluation=False, batched=True)
    val = next(iter(dm.val_dataloader()))
    validate(val, dims, evaluation=True, batched=True)
    assert val["targets"]["alt_trajectories"].shape == (4, 6, 8, 3)
    assert next(iter(dm.test_dataloader()))["meta"]["split"] == ["test", "test"]


def test_invalid_sample_raises_with_its_name(monkeypatch):
    source = WorldSource(CONFIG, "tiny")
    dataset = source.dataset("train")
    original = dataset.world.sample

    def broken(split, index):
        sample = original(split, index)
        sample["targets"]["trajectory"][3, 0] = np.nan
        return sample

    monkeypatch.setattr(dataset.world, "sample", broken)
    with pytest.raises(ContractError, match=r"sample train\[2\] .*targets.trajectory: contains NaN"):
        dataset[2]
    with pytest.raises(IndexError):
        dataset[6]


def test_data_module_from_a_config_dict():
    from jsonargparse import ArgumentParser

    parser = ArgumentParser()
    parser.add_class_arguments(DrivingDataModule, "data")
    cfg = parser.parse_object({"data": {"batch_size": 2, "source": {
        "class_path": "mapworld.data.datamodule.WorldSource",
        "init_args": {"profile": "tiny", "world": {"val_size": 3, "k_gt": 2}}}}})
    dm = parser.instantiate(cfg).data
    batch = next(iter(dm.val_dataloader()))
    assert batch["targets"]["alt_trajectories"].shape == (2, 2, 8, 3)


@pytest.mark.parametrize("name", ["world.yaml", "world_tiny.yaml"])
def test_shipped_data_configs_build_the_data_module(name):
    import pathlib

    from jsonargparse import ArgumentParser
    from lightning import LightningDataModule

    path = pathlib.Path(__file__).parents[1] / "configs" / "data" / name
    parser = ArgumentParser()
    parser.add_subclass_arguments(LightningDataModule, "data")
    dm = parser.instantiate(parser.parse_path(str(path))).data
    assert isinstance(dm, DrivingDataModule)
    assert len(dm.dataset("val")) == dm.source.world.val_size
    if name == "world_tiny.yaml":
        batch = next(iter(dm.val_dataloader()))
        validate(batch, Dims(H=32, W=64), evaluation=True, batched=True)
