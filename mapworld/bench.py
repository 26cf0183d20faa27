"""Benchmarks (not tests): throughput numbers, the last printed line is a JSON object."""

from __future__ import annotations

import csv
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from .data.world import EmbeddedWorld, WorldConfig


def _rate(world: EmbeddedWorld, split: str, start: int, n: int) -> float:
    t0 = time.perf_counter()
    for i in range(start, start + n):
        world.sample(split, i)
    return n / (time.perf_counter() - t0)


def bench_data(profile: str = "default", n: int = 200, runs: int = 3, seed: int = 0, sensors: bool = True) -> dict:
    """Samples per second on one core: training samples and evaluation samples (with K_gt and prev).

    Each run draws fresh indices (no run reuses another's samples); the result is the median.
    """
    torch.set_num_threads(1)  # OpenCV runs on one thread already (mapworld.core.raster)
    world = EmbeddedWorld(WorldConfig(seed=seed), profile, sensors=sensors)
    world.sample("train", 0)  # imports and caches warm
    train = [_rate(world, "train", 1 + r * n, n) for r in range(runs)]
    n_eval = max(n // 4, 1)
    evals = [_rate(world, "val", r * n_eval, n_eval) for r in range(runs)]
    return {
        "benchmark": "data",
        "profile": profile,
        "sensors": sensors,
        "threads": 1,
        "samples_per_s": round(statistics.median(train), 2),
        "eval_samples_per_s": round(statistics.median(evals), 2),
        "train_runs": [round(x, 2) for x in train],
        "eval_runs": [round(x, 2) for x in evals],
        "samples_per_run": n,
        "eval_samples_per_run": n_eval,
    }


def print_result(result: dict) -> None:
    for k, v in result.items():
        print(f"{k}: {v}")
    print(json.dumps(result))


def bench_cache(directory: str, n: int = 1000, runs: int = 3) -> dict:
    """Samples per second read from a feature cache on one core (shards opened and verified first)."""
    from .core.profiles import get_profile
    from .data.cache import CachedDataset, CacheSpec, read_index
    from .data.contract import Dims

    torch.set_num_threads(1)
    index = read_index(directory)
    spec = CacheSpec(**{**index["spec"], "groups": tuple(index["spec"]["groups"])})
    dataset = CachedDataset(directory, spec, Dims.of(get_profile(spec.profile)))
    n = min(n, len(dataset))
    order = np.random.default_rng(0).permutation(len(dataset))
    dataset.open_shards()  # checksums once, as a training run's first epoch does
    rates = []
    for r in range(runs):
        idx = np.roll(order, r * 7)[:n]
        t0 = time.perf_counter()
        for i in idx:
            dataset[int(i)]
        rates.append(n / (time.perf_counter() - t0))
    return {"benchmark": "cache", "cache": str(directory), "profile": spec.profile, "threads": 1,
            "cache_samples_per_s": round(statistics.median(rates), 1), "runs": [round(x, 1) for x in rates],
            "samples_per_run": n}


def bench_breakdown(profile: str = "default", n: int = 60, seed: int = 0) -> dict:
    """Milliseconds per training sample spent in each stage of generation, one thread (medians over ``n``)."""
    from .core.targets import lidar_histogram
    from .data import sensors
    from .data.world import generator as G
    from .data.world.scenarios import build
    from .data.world.traffic import Simulator

    torch.set_num_threads(1)
    world = EmbeddedWorld(WorldConfig(seed=seed), profile)
    stats = world.config.stats_for("train")
    world.sample("train", 0)
    stages: dict[str, list[float]] = {}

    def timed(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        stages.setdefault(name, []).append((time.perf_counter() - t0) * 1000)
        return out

    for i in range(1, n + 1):
        rng = world.rng("train", i, 0)
        kind = world._types[int(rng.choice(len(world._types), p=world._p))]
        plan = timed("scene_build", build, kind, rng, stats)
        sim = timed("simulator_setup", Simulator, plan.scene)
        roll = timed("simulation", sim.run)
        ego = sim.vehicle_poses(roll.s[:1])[0]
        agents = timed("agents", G.collect_agents, plan, sim, roll)
        timed("validity_checks", world.expert_is_valid, plan, ego, agents)
        origin = ego[G.K_NOW]
        layers = timed("bev_map", world.bev_map_layers, plan, origin)
        for k in (G.K_NOW, G.K_NOW + 20, G.K_NOW + 40):
            timed("bev_agents", world.bev_semantic, layers, agents, k, origin)
        timed("scene_context", world.scene_context, plan, sim, roll, agents, ego, origin)
        rig = timed("sensor_structures", G.SensorRig, world, plan, agents, ego, np.random.default_rng(i))
        prisms = timed("sensor_prisms", rig.prisms, G.K_NOW)
        m = plan.scene.roadmap
        timed("cameras", sensors.render_cameras, world.profile, m, G._map_rings(m).rings, origin, prisms,
              world.profile.ground_texture_res)
        points = timed("lidar_cast", sensors.cast, prisms, world.profile.lidar, np.random.default_rng(i))
        timed("lidar_histogram", lidar_histogram, points, world.profile.lidar_pixels_per_meter)
    per_sample = {k: round(statistics.median(v) * (3 if k == "bev_agents" else 1), 3) for k, v in stages.items()}
    return {"benchmark": "data_breakdown", "profile": profile, "threads": 1, "samples": n,
            "ms_per_sample": per_sample, "total_ms": round(sum(per_sample.values()), 2)}


def bench_score(n: int = 256, batch_size: int = 128, runs: int = 3, seed: int = 0, threads: int = 2) -> dict:
    """Scenes per second of the metric suite on ``n`` val scenes (generated before timing).

    ``scenes_per_s``: PDMS (v1) of given proposals (the logged human plans) with PDM-Closed
    precomputed, as NAVSIM scores against its metric cache. ``scenes_per_s_full``: PDM-Closed
    (15 candidates simulated and scored), PDMS, EPDMS with the human filter and EC (the plan of
    the earlier frame simulated too). Median of ``runs``; ``threads`` torch threads.
    """
    from .data.contract import collate, to_torch
    from .metrics.pdm_closed import pdm_closed
    from .metrics.reference import reference_plan
    from .metrics.scorer import score_plans

    torch.set_num_threads(threads)
    world = EmbeddedWorld(WorldConfig(seed=seed), "tiny")
    batches = [collate([to_torch(world.sample("val", i)) for i in range(s, min(s + batch_size, n))])
               for s in range(0, n, batch_size)]
    plans = [reference_plan("human", b)[:2] for b in batches]
    closed = [pdm_closed(b["scene"], b["scene"]["ego_state"].double()) for b in batches]

    def timed(fn) -> float:
        t0 = time.perf_counter()
        for i, b in enumerate(batches):
            fn(i, b)
        return n / (time.perf_counter() - t0)

    def v1(i, b):
        score_plans(plans[i][0], b["scene"], closed=closed[i], epdms=False)

    def full(i, b):
        score_plans(plans[i][0], b["scene"], prev_plan=plans[i][1], prev_state=b["features"]["prev"]["ego_state"])

    timed(v1)  # warm-up
    fast = [timed(v1) for _ in range(runs)]
    slow = [timed(full) for _ in range(runs)]
    return {"benchmark": "score", "scenes": n, "batch_size": batch_size, "threads": threads,
            "scenes_per_s": round(statistics.median(fast), 1), "scenes_per_s_full": round(statistics.median(slow), 1),
            "runs": [round(x, 1) for x in fast], "runs_full": [round(x, 1) for x in slow]}


def bench_train(configs: list[str], steps: int = 30, warmup: int = 5) -> dict:
    """Training samples per second and peak memory of a zoo config (its data, model and recipe).

    Runs ``warmup + steps`` optimisation steps without validation or logging; the rate is over
    the last ``steps``. Peak memory: the process's max resident set on CPU, or the accelerator's
    peak allocation when the model trains on CUDA.
    """
    import resource

    import lightning as L

    from .lightning_cli import lightning_cli

    args = [a for c in configs for a in ("--config", c)]
    cli = lightning_cli(args, run=False)
    model, data = cli.model, cli.datamodule
    times: list[float] = []

    class Clock(L.Callback):
        def on_train_batch_end(self, trainer, *_):
            times.append(time.perf_counter())

    from lightning.pytorch.accelerators import CUDAAccelerator

    accelerator = "cuda" if isinstance(cli.trainer.accelerator, CUDAAccelerator) else "cpu"
    trainer = L.Trainer(accelerator=accelerator, devices=1, max_steps=warmup + steps, logger=False, enable_checkpointing=False,
                        limit_val_batches=0, enable_progress_bar=False, callbacks=[Clock()])
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    trainer.fit(model, datamodule=data)
    rate = steps * data.batch_size / (times[-1] - times[warmup - 1])
    if next(model.parameters()).is_cuda:
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"benchmark": "train", "configs": configs, "steps": steps, "batch_size": data.batch_size,
            "train_samples_per_s": round(rate, 2), "peak_mem_mb": round(peak, 1)}


def bench_backbone(options: list[str], profile: str = "default", batch_size: int = 8, runs: int = 5,
                   threads: int = 2, backbone: str = "resnet18") -> dict:
    """Training cost of TransFuser's backbone (``TransfuserBackbone``: both encoders, the four GPT fusions,
    the top-down path) for LiDAR grid / output stride pairs ``"PIXELS/STRIDE"``, on ``profile``'s camera:
    the BEV token grid, the top-down (planning) BEV and the median seconds of one forward + backward + fused
    Adam step on random inputs over ``runs`` steps after one warm-up. The issue's options for spatial BEV
    at the default profile are compared in one run, so their ratios are on the same machine state."""
    from .core.profiles import get_profile
    from .models.perception import TransfuserBackbone

    torch.set_num_threads(threads)
    camera = get_profile(profile)
    rows = []
    for option in options:
        try:
            pixels, stride = (int(v) for v in option.split("/"))
        except ValueError:
            raise ValueError(f"--options {option!r}: expected PIXELS/STRIDE, e.g. 128/16") from None
        torch.manual_seed(0)
        net = TransfuserBackbone((camera.camera_height, camera.camera_width), (pixels, pixels), backbone, backbone,
                                 lidar_output_stride=stride)
        image = torch.rand(batch_size, 3, camera.camera_height, camera.camera_width)
        lidar = torch.rand(batch_size, 1, pixels, pixels)
        optimiser = torch.optim.Adam(net.parameters(), fused=True)
        times = []
        for i in range(runs + 1):
            t0 = time.perf_counter()
            top_down, fused = net(image, lidar)
            (top_down.mean() + fused.mean()).backward()
            optimiser.step()
            optimiser.zero_grad()
            if i:
                times.append(time.perf_counter() - t0)
        rows.append({"lidar_pixels": pixels, "output_stride": stride, "bev_tokens": list(net.lidar_anchors),
                     "planning_bev": list(top_down.shape[2:]), "step_s": round(statistics.median(times), 3)})
    base = rows[0]["step_s"]
    for row in rows:
        row["vs_first"] = round(row["step_s"] / base, 2)
    return {"benchmark": "backbone", "profile": profile, "backbone": backbone, "batch_size": batch_size,
            "threads": threads, "runs": runs, "options": rows}


def time_plans(models: dict[str, torch.nn.Module], batch: dict, runs: int = 30, warmup: int = 5) -> dict[str, float]:
    """Median milliseconds per sample of each model's eval-mode ``plan`` on ``batch``: ``warmup`` calls
    each, then ``runs`` rounds timing the models in turn (interleaved, so drift hits all alike)."""
    b = len(batch["meta"]["token"])
    times: dict[str, list[float]] = {name: [] for name in models}
    with torch.inference_mode():
        for model in models.values():
            for _ in range(warmup):
                model.plan(batch)
        for _ in range(runs):
            for name, model in models.items():
                t0 = time.perf_counter()
                model.plan(batch)
                times[name].append(time.perf_counter() - t0)
    return {name: round(1000 * statistics.median(t) / b, 3) for name, t in times.items()}


def bench_latency(models: list[str], profile: str = "default", batch_sizes: tuple[int, ...] = (1, 8),
                  runs: int = 30, warmup: int = 5, threads: int = 2, backbone: str | None = None,
                  seed: int = 0) -> dict:
    """Inference latency per sample of registered models, measured in one run.

    Each model is built by ``create_model(name, profile=...)`` (its registry defaults, which are
    the papers' models; ``backbone`` replaces both encoders), put in eval mode and run under
    ``torch.inference_mode`` on one real sample of the embedded world repeated to each batch size,
    with ``threads`` intra-op threads for every model. A model runs what its ``plan`` runs in eval
    mode: the plan and its modes, no training-only heads or world model. After ``warmup`` calls
    per model, ``runs`` rounds time each model in turn (interleaved, so drift hits all alike);
    the figure is the median time per call divided by the batch size. Ratios are against the
    last model named.
    """
    from .data.contract import collate, to_torch
    from .data.datamodule import DrivingDataModule, WorldSource
    from .models import create_model

    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    overrides = {"image_backbone": backbone, "lidar_backbone": backbone} if backbone else {}
    built = {name: create_model(name, profile=profile, **overrides).eval() for name in models}
    data = DrivingDataModule(WorldSource(WorldConfig(), profile))
    for model in built.values():
        if hasattr(model, "anchor_set"):  # the split's anchors if built, else any of the right shape: same cost
            model.anchor_set.for_timing(data)
    sample = to_torch(EmbeddedWorld(WorldConfig(), profile, sensors=True).sample("val", 0))
    per_batch = {str(b): time_plans(built, collate([sample] * b), runs, warmup) for b in batch_sizes}
    reference = models[-1]

    def ratios(ms: dict[str, float]) -> dict[str, float]:
        return {f"{name}/{reference}": round(ms[name] / ms[reference], 3) for name in models[:-1]}

    first = str(batch_sizes[0])
    return {"benchmark": "latency", "profile": profile, "threads": threads, "runs": runs,
            "backbone": backbone or "registry default", "latency_ms_by_batch": per_batch,
            "ratios_by_batch": {b: ratios(ms) for b, ms in per_batch.items()}, "batch_size": int(first),
            "latency_ms": per_batch[first], "ratios": ratios(per_batch[first])}


def _newest_run(root: Path) -> Path:
    runs = sorted(root.rglob("version_*"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise RuntimeError(f"no run directory under {root}")
    return runs[-1]


def bench_schedule(configs: list[str], out: str = "outputs/schedule", test: bool = True,
                   seed: int | None = None) -> dict:
    """A zoo config's default schedule as a user runs it: ``mapworld fit`` (timed, wall clock), then
    ``mapworld test`` on the whole test split with the best checkpoint (val PDMS). Planners with
    nothing to train are only tested. Each command runs in its own process, as from a shell.
    ``seed`` replaces the config's ``seed_everything``; ``test=False`` stops after fit. The last
    validation's summary (PDMS, EPDMS, open-loop and multi-modal metrics) is reported as ``val``."""
    import subprocess
    import sys

    root = Path(out)
    layers = [a for c in configs for a in ("--config", c)]
    common = [f"--trainer.logger.init_args.save_dir={root}", "--trainer.enable_progress_bar=false"]
    if seed is not None:
        common.append(f"--seed_everything={seed}")
    command = [sys.executable, "-m", "mapworld"]
    start = time.perf_counter()
    fit = subprocess.run([*command, "fit", *layers, *common], capture_output=True, text=True)
    fit_s = time.perf_counter() - start
    result = {"benchmark": "schedule", "configs": configs, "seed": seed}
    ckpt = []
    if "nothing to train" not in fit.stdout:
        if fit.returncode:
            raise RuntimeError(f"fit failed:\n{fit.stderr[-3000:]}")
        run = _newest_run(root)
        ckpt = sorted(p for p in (run / "checkpoints").glob("*.ckpt") if p.name != "last.ckpt")
        if not ckpt:
            raise RuntimeError(f"fit wrote no best checkpoint in {run / 'checkpoints'}")
        with open(run / "metrics.csv") as f:
            val = [float(r["val/pdms"]) for r in csv.DictReader(f) if r.get("val/pdms")]
        summary = json.loads((run / "val_scores" / "summary.json").read_text())
        result.update(fit_s=round(fit_s, 1), fit_run=str(run), val_pdms_best=max(val), val_pdms_curve=val,
                      val_scenes=summary["scenes"],
                      val={k: round(v, 4) for k, v in summary.items() if isinstance(v, float)})
        ckpt = [f"--ckpt_path={ckpt[-1]}"]
    if not test:
        return result
    tested = subprocess.run([*command, "test", *layers, *common, *ckpt], capture_output=True, text=True)
    if tested.returncode:
        raise RuntimeError(f"test failed:\n{tested.stderr[-3000:]}")
    summary = json.loads((_newest_run(root) / "test_scores" / "summary.json").read_text())
    result.update({f"test_{k}": summary[k] for k in ("pdms", "epdms", "scenes")})
    return result


def _mean(values) -> float | None:
    present = [v for v in values if v == v]  # NaN: not defined for that scene
    return round(statistics.fmean(present), 4) if present else None


def _trained_model_and_loader(configs: list[str], ckpt: str, split: str):
    """The model of ``configs`` with the weights of ``ckpt``, in eval mode, its data module and the loader
    of its ``split`` stage (``test`` or ``val``)."""
    from .lightning_cli import lightning_cli

    cli = lightning_cli([a for c in configs for a in ("--config", c)], run=False)
    model, data = cli.model, cli.datamodule
    model.load_state_dict(torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"])
    model.eval()
    return model, data, data.test_dataloader() if split == "test" else data.val_dataloader()


def perception_probe(model, batches, match_m: float = 2.0) -> dict:
    """What a TransFuser-style perception has learned, on ``batches``: the IoU of its BEV semantic map with
    ``targets.bev_semantic`` for each of NAVSIM's 7 classes; the vehicles it detects (a predicted box with a
    positive validity logit whose centre is within ``match_m`` of a labelled vehicle: recall over
    ``targets.agent_labels``, precision over the predicted boxes); and how far its plan moves (mean L2 over
    the 8 poses, m) when the camera, the LiDAR or both are blanked, beside its distance to the expert's.

    The auxiliary heads run in eval mode here (``plan`` skips them at inference)."""
    from .core.raster import BEV_CLASSES

    needed = ("backbone", "bev_semantic_head", "agent_head", "perceive", "sensor_inputs", "blank_sensors")
    missing = [a for a in needed if not hasattr(model, a)]
    if missing:
        raise ValueError(f"bench perception: {type(model).__name__} has no TransFuser perception "
                         f"({', '.join(missing)} missing); it probes TransFuser, LTF and the planners built on them")
    inter, union = np.zeros(len(BEV_CLASSES)), np.zeros(len(BEV_CLASSES))
    found = labelled = hits = predicted = 0
    shifts = {"camera": [], "lidar": [], "camera_lidar": []}
    to_expert, scenes = [], 0
    blanked = model.blank_sensors
    with torch.no_grad():
        for batch in batches:
            model.blank_sensors = ()
            bev_map, _ = model.backbone(*model.sensor_inputs(batch), top_down=True)
            pred, target = model.bev_semantic_head(bev_map).argmax(1), batch["targets"]["bev_semantic"]
            for c in range(len(BEV_CLASSES)):
                inter[c] += ((pred == c) & (target == c)).sum().item()
                union[c] += ((pred == c) | (target == c)).sum().item()
            boxes, logits = model.agent_head(model.perceive(batch).agent_queries)
            for i in range(len(boxes)):
                mine = boxes[i][logits[i].reshape(-1) > 0][:, :2]
                truth = batch["targets"]["agent_states"][i][batch["targets"]["agent_labels"][i].bool()][:, :2].float()
                labelled, predicted = labelled + len(truth), predicted + len(mine)
                if len(mine) and len(truth):
                    d = torch.cdist(truth, mine)
                    found += int((d.min(1).values < match_m).sum())
                    hits += int((d.min(0).values < match_m).sum())
            full = model.plan(batch)["trajectory"][..., :2]
            expert = batch["targets"]["trajectory"][..., :2].float()
            to_expert += (full - expert).norm(dim=-1).mean(-1).tolist()
            for name in shifts:
                model.blank_sensors = tuple(name.split("_"))
                shifts[name] += (model.plan(batch)["trajectory"][..., :2] - full).norm(dim=-1).mean(-1).tolist()
            scenes += len(full)
    model.blank_sensors = blanked
    return {"scenes": scenes,
            "bev_iou": {c: (round(float(inter[i] / union[i]), 4) if union[i] else None) for i, c in enumerate(BEV_CLASSES)},
            "vehicles": {"labelled": labelled, "predicted": predicted, "match_m": match_m,
                         "recall": round(found / labelled, 4) if labelled else None,
                         "precision": round(hits / predicted, 4) if predicted else None},
            "plan_to_expert_m": _mean(to_expert),
            "plan_shift_m": {f"blank_{k}": _mean(v) for k, v in shifts.items()}}


def bench_perception(configs: list[str], ckpt: str, split: str = "val", n: int | None = None) -> dict:
    """:func:`perception_probe` of a trained TransFuser-style checkpoint on the first ``n`` scenes of a split."""
    model, data, loader = _trained_model_and_loader(configs, ckpt, split)
    batches, seen = [], 0
    for batch in loader:
        batches.append(batch)
        seen += len(batch["meta"]["token"])
        if n is not None and seen >= n:
            break
    return {"benchmark": "perception", "configs": configs, "ckpt": ckpt, "split": split,
            "split_name": data.splits[split], **perception_probe(model, batches)}


def bench_sensor_ablation(configs: list[str], ckpt: str, split: str = "test", n: int | None = None,
                          variants: tuple[tuple[str, ...], ...] = ((), ("camera",), ("lidar",))) -> dict:
    """PDMS of one trained sensor planner with each input blanked in turn, on the whole split and on
    the scenes each sensor should matter for: ``red_light`` scenes (the light is seen by the camera
    only) and scenes with a vehicle in the LiDAR range (``targets.agent_labels`` has one).

    The data is generated and PDM-Closed run once per batch; every variant plans and is scored on
    the same batches.
    """
    from .metrics.pdm_closed import pdm_closed
    from .metrics.scorer import DrivingScore

    model, data, loader = _trained_model_and_loader(configs, ckpt, split)
    scores = {v: DrivingScore() for v in variants}
    with_agents: dict[str, bool] = {}
    seen = 0
    with torch.no_grad():
        for batch in loader:
            for token, has in zip(batch["meta"]["token"], batch["targets"]["agent_labels"].any(-1).tolist(), strict=True):
                with_agents[token] = has
            closed = pdm_closed(batch["scene"], batch["scene"]["ego_state"].double())  # the scene's, not the variant's
            for variant, metric in scores.items():
                model.blank_sensors = variant
                prev = model.plan_earlier(batch)
                metric.update(model.plan(batch)["trajectory"], batch["scene"], batch["meta"],
                              prev_plan=None if prev is None else prev[0], prev_state=None if prev is None else prev[1],
                              closed=closed)
            seen += len(batch["meta"]["token"])
            if n is not None and seen >= n:
                break
    from .metrics.intervals import paired_bootstrap

    result = {"benchmark": "sensor_ablation", "configs": configs, "ckpt": ckpt, "split": split,
              "split_name": data.splits[split], "scenes": seen}
    per_scene = {}
    for variant, metric in scores.items():
        rows = metric.rows()
        groups = {"all": rows, "red_light": [r for r in rows if r["scenario_type"] == "red_light"],
                  "with_agents": [r for r in rows if with_agents[r["token"]]],
                  "without_agents": [r for r in rows if not with_agents[r["token"]]]}
        name = "blank_" + "_".join(variant) if variant else "full"
        per_scene[name] = {g: {r["token"]: float(r["pdms"]) for r in rs} for g, rs in groups.items()}
        result[name] = {g: {"pdms": _mean(r["pdms"] for r in rs), "epdms": _mean(r["epdms"] for r in rs),
                            "scenes": len(rs)} for g, rs in groups.items()}
    # the drop from blanking each input: full - blanked PDMS, scene by scene, with its paired 95 % interval
    result["drop"] = {}
    for name in (n for n in per_scene if n != "full"):
        result["drop"][name] = {}
        for group, full in per_scene["full"].items():
            tokens = sorted(full)
            if not tokens:
                continue
            test = paired_bootstrap(np.array([full[t] for t in tokens]),
                                    np.array([per_scene[name][group][t] for t in tokens]), np.random.default_rng(0))
            result["drop"][name][group] = {**test, "scenes": len(tokens)}
    return result


def bench_diffusion_noise(configs: list[str], ckpt: str, scales: tuple[float, ...] = (1.0, 0.0), split: str = "val",
                          n: int = 64) -> dict:
    """How much of its start noise a trained diffusion planner removes: open-loop L2 at 1 and 3 s and
    the mean second difference of the plan's waypoints (m, 0.5 s apart; the expert's for reference) on
    the first ``n`` scenes, with the inference noise (DiffusionDrive's truncated step) scaled by each of
    ``scales``. A plan that inherits the noise has second differences near sqrt(6) x the noise std."""
    from .lightning_cli import lightning_cli

    cli = lightning_cli([a for c in configs for a in ("--config", c)], run=False)
    model, data = cli.model, cli.datamodule
    if not hasattr(model, "diffusion"):
        raise ValueError(f"bench diffusion-noise: {type(model).__name__} is not a diffusion planner")
    model.load_state_dict(torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"])
    model.eval()
    batches, seen = [], 0
    for batch in data.val_dataloader() if split == "val" else data.test_dataloader():
        batches.append(batch)
        seen += len(batch["meta"]["token"])
        if seen >= n:
            break

    def second_difference(xy: torch.Tensor) -> torch.Tensor:
        return (xy[:, 2:] - 2 * xy[:, 1:-1] + xy[:, :-2]).norm(dim=-1).mean(-1)

    expert = torch.cat([b["targets"]["trajectory"][..., :2] for b in batches])[:n]
    result = {"benchmark": "diffusion_noise", "configs": configs, "ckpt": ckpt, "split": split, "scenes": len(expert),
              "expert_second_difference_m": round(float(second_difference(expert).mean()), 3)}
    add_noise = model.diffusion.add_noise
    try:
        for scale in scales:
            model.diffusion.add_noise = lambda x0, noise, t, s=scale: add_noise(x0, s * noise, t)
            with torch.no_grad():
                plans = torch.cat([model.plan(b)["trajectory"][..., :2] for b in batches])[:n]
            error = (plans - expert).norm(dim=-1)
            result[f"noise_x{scale:g}"] = {"l2_at_1s": round(float(error[:, 1].mean()), 3),
                                           "l2_at_3s": round(float(error[:, 5].mean()), 3),
                                           "second_difference_m": round(float(second_difference(plans).mean()), 3)}
    finally:
        model.diffusion.add_noise = add_noise
    return result


def _digest(value, h=None, prefix: str = "") -> str:
    """sha256 over a nested dict of arrays and scalars: every key path, dtype, shape and byte."""
    import hashlib

    h = h or hashlib.sha256()
    if isinstance(value, dict):
        for key in sorted(value):
            _digest(value[key], h, f"{prefix}.{key}")
    elif isinstance(value, np.ndarray):
        h.update(f"{prefix}:{value.dtype}:{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    else:
        h.update(f"{prefix}={value!r}".encode())
    return h.hexdigest()


def bench_fingerprint(seed: int = 0, scenes: int = 200, against: str | None = None) -> dict:
    """What a behaviour-preserving change must leave as it was, as hashes: one sample of every scenario
    type in every split (tiny profile, cameras, LiDAR and the future frame's sensors on; two per split at
    the default profile), and the per-scene CSV of the three reference planners scored on ``scenes``
    val scenes. ``against``: the JSON of an earlier run (e.g. on the commit before a refactor); the
    result then lists what differs (``equal`` true when nothing does)."""
    import hashlib
    import tempfile

    from .data.world import SCENARIO_TYPES, SPLITS
    from .data.world.config import WORLD_VERSION
    from .metrics.reference import PLANNERS
    from .scoring import score_planners

    plain = EmbeddedWorld(WorldConfig(seed=seed), "tiny")
    samples, keys = {}, {}
    for profile, per_split in (("tiny", len(SCENARIO_TYPES)), ("default", 2)):
        world = EmbeddedWorld(WorldConfig(seed=seed), profile, sensors=True, future_sensors=True)
        for split in SPLITS:
            first: dict[str, int] = {}
            for i in range(world.config.size(split)):
                first.setdefault(plain.sample(split, i)["meta"]["scenario_type"], i)
                if len(first) == per_split:
                    break
            for kind, i in sorted(first.items()):
                sample = world.sample(split, i)
                samples[f"{profile}/{split}/{i}/{kind}"] = _digest(sample)
                keys.setdefault(profile, sorted(f"{g}.{k}" for g in sample for k in sample[g]))
    with tempfile.TemporaryDirectory() as out:
        outs = {planner: Path(out) / planner for planner in PLANNERS}
        score_planners(list(PLANNERS), n=scenes, seed=seed, outs=outs, workers=2)
        scores = {p: hashlib.sha256((outs[p] / "per_scene.csv").read_bytes()).hexdigest() for p in PLANNERS}
    result = {"benchmark": "fingerprint", "world_version": WORLD_VERSION, "seed": seed, "samples": samples,
              "keys": keys, "scores": scores}
    if against:
        before = json.loads(Path(against).read_text().strip().splitlines()[-1])
        differ = [f"samples.{k}" for k in sorted(set(samples) | set(before["samples"]))
                  if samples.get(k) != before["samples"].get(k)]
        differ += [f"keys.{p}" for p in sorted(set(keys) | set(before["keys"])) if keys.get(p) != before["keys"].get(p)]
        differ += [f"scores.{p}" for p in sorted(set(scores) | set(before["scores"]))
                   if scores.get(p) != before["scores"].get(p)]
        result.update(against=str(against), differ=differ, equal=not differ)
    return result
