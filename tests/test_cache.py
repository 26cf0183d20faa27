"""Feature cache: bit-identical round trip, resume, checksums, identity, bad directories."""

import json
import shutil

import numpy as np
import pytest
from helpers import digest, run_cli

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


def test_corrupted_or_truncated_shard_is_named(built, tmp_path, capsys):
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
    res = run_cli(capsys, "data", "verify", str(copy))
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


def test_cli_builds_a_cache(tmp_path, capsys):
    out = tmp_path / "train"
    res = run_cli(capsys, "data", "cache", "--split", "train", "--size", "5", "--profile", "tiny", "--to", str(out),
                  "--workers", "1")
    assert res.returncode == 0, res.stderr
    assert "data cache train (shards): 1/1 (100 %), " in res.stderr, "a progress line off a terminal"
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["samples"] == 5 and (out / "index.json").exists()
    res = run_cli(capsys, "data", "cache", "--split", "train", "--to", str(tmp_path / "x"), "--groups", "features,pixels")
    assert res.returncode == 2 and "unknown group 'pixels'" in res.stderr
    assert np.isfinite(summary["bytes_per_sample"])


def _rank_reads(rank, port, directory, queue):
    import torch
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    config = WorldConfig(train_size=22)
    module = DrivingDataModule(WorldSource(config, "tiny", sensors=False, cache={"train": directory}), batch_size=4,
                               seed=3)
    loader = module.train_dataloader()
    indices = list(loader.sampler)
    tokens = [t for batch in loader for t in batch["meta"]["token"]]
    queue.put((rank, indices, tokens, loader.dataset.opened_shards(), loader.sampler.own_shards()))
    dist.destroy_process_group()


def test_ddp_ranks_read_their_own_cache_shards(tmp_path):
    """A real 2-process gloo group: each rank's training loader reads only the shards dealt to it, both
    yield equally many samples, and together they cover the split."""
    import multiprocessing as mp
    import socket

    from mapworld.data.world import EmbeddedWorld

    config = WorldConfig(train_size=22)
    source = WorldSource(config, "tiny", sensors=False)
    write_cache(source.generator, source.cache_spec("train", shard_size=4), tmp_path / "train", workers=1,
                progress=False)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_rank_reads, args=(r, port, str(tmp_path / "train"), queue)) for r in range(2)]
    for p in procs:
        p.start()
    got = {r: rest for r, *rest in (queue.get(timeout=180) for _ in procs)}
    for p in procs:
        p.join(timeout=60)
    shards = [(a, min(4, 22 - a)) for a in range(0, 22, 4)]  # 6 shards, the last of 2
    owned = [set(got[r][3]) for r in range(2)]
    assert owned[0].isdisjoint(owned[1]) and owned[0] | owned[1] == set(range(6))
    for r in range(2):
        indices, tokens, opened, own = got[r]
        assert set(opened) == set(own)  # nothing else was opened on this rank
        assert {i for i in indices} <= {i for s in own for i in range(shards[s][0], sum(shards[s]))}
        assert len(indices) == len(tokens) == 12  # 3 shards' worth of 4 on both ranks (one pads by repeating)
    world = EmbeddedWorld(config, "tiny")
    seen = {t for r in range(2) for t in got[r][1]}
    assert seen == {world.token("train", i) for i in range(22)}  # every sample, each epoch
