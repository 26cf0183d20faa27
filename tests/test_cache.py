"""Feature cache: bit-identical round trip, resume, checksums, identity, bad directories."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import digest

from mapworld.data.cache import CacheError, verify_cache, write_cache
from mapworld.data.datamodule import DrivingDataModule, WorldSource
from mapworld.data.world import WorldConfig

CONFIG = WorldConfig(train_size=6, val_size=6)
ALL = ("features", "targets", "scene", "meta")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    source = WorldSource(CONFIG, "tiny", sensors=True)
    directory = tmp_path_factory.mktemp("cache") / "val"
    spec = source.cache_spec("val", groups=ALL, shard_size=4)
    write_cache(source.generator, spec, directory, workers=2, progress=False)
    return source, directory


def test_round_trip_is_bit_identical(built):
    source, directory = built
    cached = WorldSource(CONFIG, "tiny", sensors=True, cache={"val": str(directory)})
    live, stored = source.dataset("val"), cached.dataset("val")
    assert len(stored) == 6
    for i in range(6):
        assert digest(stored[i]) == digest(live[i]), f"cached val[{i}] differs from the generated sample"
    report = verify_cache(directory)
    assert report["shards"] == 2 and report["samples"] == 6 and report["bytes_per_sample"] > 0
    batch = next(iter(DrivingDataModule(cached, batch_size=3).val_dataloader()))
    assert batch["features"]["camera"].shape == (3, 3, 32, 128)


def test_resume_rebuilds_only_missing_shards(built, tmp_path):
    source, directory = built
    copy = tmp_path / "val"
    shutil.copytree(directory, copy)
    kept = copy / "shards" / "shard-00000" / "manifest.json"
    stamp = kept.stat().st_mtime_ns
    shutil.rmtree(copy / "shards" / "shard-00001")
    (copy / "shards" / "shard-00001.tmp-999").mkdir()  # left by an interrupted run
    (copy / "index.json").unlink()
    write_cache(source.generator, source.cache_spec("val", groups=ALL, shard_size=4), copy, workers=1,
                progress=False)
    assert kept.stat().st_mtime_ns == stamp, "an intact shard was rebuilt"
    assert not list((copy / "shards").glob("*.tmp-*"))
    assert verify_cache(copy)["samples"] == 6


def test_corrupted_or_truncated_shard_is_named(built, tmp_path):
    source, directory = built
    copy = tmp_path / "val"
    shutil.copytree(directory, copy)
    victim = copy / "shards" / "shard-00001" / "features.camera.npy"
    data = bytearray(victim.read_bytes())
    data[-10] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(CacheError, match=r"shard-00001 is corrupted .*features.camera.npy.*mapworld data cache"):
        verify_cache(copy)
    dataset = WorldSource(CONFIG, "tiny", sensors=True, cache={"val": str(copy)}).dataset("val")
    dataset[0]  # shard 0 is intact
    with pytest.raises(CacheError, match="shard-00001"):
        dataset[5]
    victim.write_bytes(bytes(data[:100]))  # truncated
    res = subprocess.run([sys.executable, "-m", "mapworld", "data", "verify", str(copy)], capture_output=True,
                         text=True)
    assert res.returncode == 2 and "shard-00001" in res.stderr


def test_cache_for_another_config_is_refused(built, tmp_path):
    _, directory = built
    with pytest.raises(CacheError, match="identity=.*rebuild it with: mapworld data cache --split val"):
        WorldSource(WorldConfig(train_size=6, val_size=6, seed=1), "tiny", sensors=True,
                    cache={"val": str(directory)}).dataset("val")
    with pytest.raises(CacheError, match="sensors=True"):
        WorldSource(CONFIG, "tiny", sensors=False, cache={"val": str(directory)}).dataset("val")
    with pytest.raises(CacheError, match="does not exist"):
        WorldSource(CONFIG, "tiny", cache={"val": str(tmp_path / "nowhere")}).dataset("val")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "index.json").write_text("{not json")
    with pytest.raises(CacheError, match="cannot read index.json"):
        verify_cache(tmp_path / "junk")


def test_cli_builds_a_cache(tmp_path):
    out = tmp_path / "train"
    res = subprocess.run([sys.executable, "-m", "mapworld", "data", "cache", "--split", "train", "--size", "5",
                          "--profile", "tiny", "--to", str(out), "--workers", "1", "--quiet"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["samples"] == 5 and (out / "index.json").exists()
    res = subprocess.run([sys.executable, "-m", "mapworld", "data", "cache", "--split", "train", "--to",
                          str(tmp_path / "x"), "--groups", "features,pixels"], capture_output=True, text=True)
    assert res.returncode == 2 and "unknown group 'pixels'" in res.stderr
    assert np.isfinite(summary["bytes_per_sample"])
