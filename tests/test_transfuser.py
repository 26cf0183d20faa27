"""TransFuser and LTF: NAVSIM's shapes at the paper profile, the Hungarian agent loss, weights,
bad input, and overfitting one batch."""

import itertools
import math

import pytest
import torch
from helpers import overfit

from mapworld.data.contract import ContractError, collate, to_torch
from mapworld.data.world import EmbeddedWorld, WorldConfig
from mapworld.models import create_model
from mapworld.models.losses import agent_detection_loss, hungarian_match


def _random_features(b: int, camera: tuple[int, int], lidar: int) -> dict:
    g = torch.Generator().manual_seed(0)
    return {"features": {"camera": torch.rand(b, 3, *camera, generator=g), "lidar": torch.rand(b, 1, lidar, lidar, generator=g),
                         "ego_status": torch.rand(b, 8, generator=g)}}


def test_paper_profile_is_navsims_transfuser():
    torch.manual_seed(0)
    model = create_model("transfuser", profile="paper").eval()
    backbone = model.backbone
    assert backbone.image_anchors == (8, 32) and backbone.lidar_anchors == (8, 8)
    assert [tuple(t.pos_emb.shape) for t in backbone.transformers] == [(1, 320, c) for c in (64, 128, 256, 512)]
    assert len(model.decoder.layers) == 3 and model.query_embedding.num_embeddings == 31
    assert model.state_tokens.keyval_embedding.num_embeddings == 65
    batch = _random_features(1, (256, 1024), 256)
    with torch.no_grad():
        bev_map, fused = backbone(batch["features"]["camera"], batch["features"]["lidar"])
        keyval = model.state_tokens(fused, batch["features"]["ego_status"])
        inference = model.plan(batch)  # eval: the plan only, no training heads
        out = model.train().plan(batch)
    assert tuple(fused.shape) == (1, 512, 8, 8) and tuple(bev_map.shape) == (1, 64, 64, 64)
    assert tuple(keyval.shape) == (1, 65, 256)
    assert set(inference) == {"trajectory"}
    assert {k: tuple(v.shape) for k, v in out.items()} == {
        "trajectory": (1, 8, 3), "agent_states": (1, 30, 5), "agent_labels": (1, 30), "bev_semantic": (1, 7, 128, 256)}
    assert out["trajectory"][..., 2].abs().max() < math.pi and out["agent_states"][..., :2].abs().max() < 32
    # NAVSIM's TransFuser has about 56 M parameters with two ResNet-34s
    assert 55e6 < sum(p.numel() for p in model.parameters()) < 57e6


def test_token_grid_follows_the_input():
    model = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18")
    assert model.backbone.image_anchors == (1, 4) and model.backbone.lidar_anchors == (1, 1)
    out = model.plan(_random_features(2, (32, 128), 32))
    assert tuple(out["bev_semantic"].shape) == (2, 7, 32, 64)


def test_hungarian_matching_is_the_cheapest_assignment_and_loss_ignores_prediction_order():
    g = torch.Generator().manual_seed(3)
    pred, logits = torch.randn(2, 5, 5, generator=g) * 5, torch.randn(2, 5, generator=g)
    gt, valid = torch.randn(2, 5, 5, generator=g) * 5, torch.tensor([[1, 1, 0, 1, 0], [0, 0, 0, 0, 0]], dtype=torch.bool)
    order = hungarian_match(pred, logits, gt, valid)

    def cost(b, perm):
        z = valid[b].float()
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits[b, list(perm)], z, reduction="none")
        l1 = (gt[b, :, :2] - pred[b, list(perm), :2]).abs().sum(-1) * z
        return float((10 * bce + l1).sum())

    for b in range(2):
        best = min(cost(b, p) for p in itertools.permutations(range(5)))
        assert cost(b, order[b].tolist()) == pytest.approx(best, rel=1e-5)
    shuffle = torch.tensor([3, 0, 4, 1, 2])
    a = agent_detection_loss(pred, logits, gt, valid)
    b = agent_detection_loss(pred[:, shuffle], logits[:, shuffle], gt, valid)
    assert torch.allclose(torch.stack(a), torch.stack(b))
    assert float(a[1]) > 0  # valid boxes are not where the predictions are


@pytest.fixture(scope="module")
def tiny_batch():
    world = EmbeddedWorld(WorldConfig(train_size=8, val_size=4), "tiny", sensors=True)
    return collate([to_torch(world.sample("train", i)) for i in range(4)])


@pytest.mark.slow
def test_overfitting_one_batch_drives_the_loss_near_zero(tiny_batch):
    """Two samples (one without agents, one with 7), 100 Adam steps (the criteria hold from step 85 on, the
    loss is lowest near 100). The BEV term keeps a floor at the tiny profile (an 8 x 8 top-down map upsampled
    to 32 x 64 classes)."""
    batch = {g: {k: v[:2] for k, v in tiny_batch[g].items()} for g in ("features", "targets")}
    torch.manual_seed(0)
    model = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18",
                         fusion_dropout=0.0)
    first, last = overfit(model, batch, 100)
    assert last["loss"] < 0.1 * first["loss"], (first, last)
    assert last["trajectory"] < 0.05 * first["trajectory"] and last["agent_class"] < 0.05, (first, last)


def test_ltf_needs_no_lidar_and_supervises_agents_in_the_camera_cone(tiny_batch):
    torch.manual_seed(0)
    model = create_model("ltf", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18")
    features = {k: v for k, v in tiny_batch["features"].items() if k != "lidar"}
    out = model.plan({"features": features})
    assert "features.lidar" not in model.inputs and tuple(out["trajectory"].shape) == (4, 8, 3)
    # an agent straight behind is not supervised: moving it changes no loss term
    batch = {"targets": {k: v.clone() for k, v in tiny_batch["targets"].items()}}
    batch["targets"]["agent_labels"][:] = False
    batch["targets"]["agent_labels"][:, 0] = True
    batch["targets"]["agent_states"][:, 0] = torch.tensor([-10.0, 0.0, 0.0, 4.5, 2.0])
    behind = model.loss(out, batch)
    batch["targets"]["agent_states"][:, 0, :2] = torch.tensor([-20.0, 5.0])
    assert float(model.loss(out, batch)["agent_box"]) == float(behind["agent_box"]) == 0.0
    assert float(create_model("transfuser", profile="tiny", image_backbone="resnet18",
                              lidar_backbone="resnet18").loss(out, batch)["agent_box"]) > 0


def test_blanked_sensors_change_the_plan_and_unknown_sensors_are_refused(tiny_batch):
    torch.manual_seed(0)
    model = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18").eval()
    with torch.no_grad():
        full = model.plan(tiny_batch)["trajectory"]
        model.blank_sensors = ("camera",)
        blanked = model.plan(tiny_batch)["trajectory"]
    assert not torch.allclose(full, blanked)
    with pytest.raises(ValueError, match="blank_sensors: unknown sensor 'radar'"):
        create_model("transfuser", profile="tiny", image_backbone="resnet18", blank_sensors=["radar"])


def test_a_batch_of_another_profile_fails_with_the_key_and_the_profile(tiny_batch):
    model = create_model("transfuser", profile="default", image_backbone="resnet18", lidar_backbone="resnet18")
    with pytest.raises(ContractError, match=r"features\.camera: expected shape \(B, 3, 64, 256\).*profile 'default'"):
        model.training_step(tiny_batch, 0)
    broken = {**tiny_batch, "targets": {**tiny_batch["targets"], "bev_semantic": tiny_batch["targets"]["bev_semantic"][:, :5]}}
    tiny = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18")
    with pytest.raises(ContractError, match=r"targets\.bev_semantic: expected shape"):
        tiny.training_step(broken, 0)


def test_image_weights_load_from_a_local_file_and_fail_clearly_without_a_source(tmp_path, monkeypatch):
    import huggingface_hub.constants
    import timm

    reference = timm.create_model("resnet18", pretrained=False)
    torch.nn.init.constant_(reference.conv1.weight, 0.25)
    path = tmp_path / "resnet18.pth"
    torch.save(reference.state_dict(), path)
    model = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18",
                         image_weights=str(path))
    loaded = model.backbone.image_encoder.state_dict()
    assert torch.equal(loaded["conv1.weight"], reference.conv1.weight)
    assert torch.equal(loaded["layer4.1.bn2.running_var"], reference.layer4[1].bn2.running_var)
    with pytest.raises(FileNotFoundError, match="image_weights: weights file .*missing.pth"):
        create_model("transfuser", profile="tiny", image_backbone="resnet18", image_weights=str(tmp_path / "missing.pth"))
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    with pytest.raises(RuntimeError, match="image_weights=true: the pretrained weights of timm model 'resnet18' "
                                           "could not be fetched.*pass the file instead"):
        create_model("transfuser", profile="tiny", image_backbone="resnet18", image_weights=True)


def test_checkpoint_round_trip_rebuilds_the_same_model(tmp_path, tiny_batch):
    import lightning as L

    from mapworld.data.datamodule import DrivingDataModule, WorldSource
    from mapworld.models.transfuser import TransFuser

    L.seed_everything(0)
    model = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18", lr=1e-3)
    dm = DrivingDataModule(WorldSource(WorldConfig(train_size=4, val_size=4), profile="tiny", sensors=True), batch_size=4)
    trainer = L.Trainer(accelerator="cpu", max_steps=1, logger=False, enable_progress_bar=False, limit_val_batches=0,
                        default_root_dir=tmp_path, enable_checkpointing=False)
    trainer.fit(model, datamodule=dm)
    trainer.save_checkpoint(tmp_path / "tf.ckpt")
    loaded = TransFuser.load_from_checkpoint(tmp_path / "tf.ckpt")
    assert loaded.profile == "tiny" and loaded.hparams.image_backbone == "resnet18"
    model.eval(), loaded.eval()
    with torch.no_grad():
        a, b = model.plan(tiny_batch), loaded.plan(tiny_batch)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_bench_sensors_scores_the_split_once_per_blanked_sensor(tmp_path):
    import pathlib

    from mapworld.bench import bench_sensor_ablation
    from mapworld.cli import main

    root = pathlib.Path(__file__).parents[1]
    configs = [str(root / "zoo" / "transfuser.yaml"), str(root / "configs" / "data" / "world_tiny.yaml")]
    main(["fit", *[a for c in configs for a in ("--config", c)], "--trainer.max_steps=1", "--trainer.limit_val_batches=1",
          f"--trainer.logger.init_args.save_dir={tmp_path}", "--trainer.enable_progress_bar=false"])
    [ckpt] = list(tmp_path.rglob("last.ckpt"))
    result = bench_sensor_ablation(configs, str(ckpt), split="test")
    assert result["scenes"] == 8
    for variant in ("full", "blank_camera", "blank_lidar"):
        groups = result[variant]
        assert groups["all"]["scenes"] == 8 == groups["with_agents"]["scenes"] + groups["without_agents"]["scenes"]
        assert 0.0 <= groups["all"]["pdms"] <= 1.0 and groups["all"]["epdms"] is not None
    for variant in ("blank_camera", "blank_lidar"):  # the drop, scene by scene, with its paired interval
        drop = result["drop"][variant]["all"]
        assert drop["scenes"] == 8
        assert drop["mean_difference"] == pytest.approx(result["full"]["all"]["pdms"] - result[variant]["all"]["pdms"], abs=2e-4)
        assert drop["ci95"][0] <= drop["mean_difference"] <= drop["ci95"][1]
    # the perception probe of the same checkpoint: BEV IoU per class, vehicles found, the plan's shift
    from mapworld.bench import bench_perception, perception_probe

    probe = bench_perception(configs, str(ckpt), split="test", n=4)
    assert probe["scenes"] == 4 and probe["split_name"] == "test"
    assert set(probe["bev_iou"]) == {"background", "road", "walkways", "centerline", "static_objects", "vehicles",
                                     "pedestrians"}
    assert all(v is None or 0.0 <= v <= 1.0 for v in probe["bev_iou"].values()) and probe["bev_iou"]["road"] is not None
    cars = probe["vehicles"]
    assert cars["labelled"] > 0 and (cars["recall"] is None) == (cars["labelled"] == 0) and 0 <= cars["recall"] <= 1
    shifts = probe["plan_shift_m"]
    assert set(shifts) == {"blank_camera", "blank_lidar", "blank_camera_lidar"} and all(v >= 0 for v in shifts.values())
    assert shifts["blank_camera_lidar"] > 0 and probe["plan_to_expert_m"] > 0  # the plan reads its sensors
    from mapworld.models import create_model

    with pytest.raises(ValueError, match="EgoStatusMLP has no TransFuser perception"):
        perception_probe(create_model("ego_mlp"), [])


def test_a_smaller_lidar_output_stride_gives_a_finer_bev_token_grid(tiny_batch):
    """timm's dilated stages (``lidar_output_stride``): the tiny profile's 32 px LiDAR grid gives 1 x 1 BEV
    tokens at NAVSIM's stride 32, 2 x 2 at 16 and 4 x 4 at 8; TransFuser and MAP-World train on each."""
    batch = {g: {k: v[:2] for k, v in tiny_batch[g].items()} for g in ("features", "targets")}
    for stride, grid in ((32, (1, 1)), (16, (2, 2)), (8, (4, 4))):
        for name in ("transfuser", "map_world"):
            torch.manual_seed(0)
            model = create_model(name, profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18",
                                 lidar_output_stride=stride, **({"num_modes": 2} if name == "map_world" else {}))
            assert model.backbone.lidar_anchors == grid and model.hparams.lidar_output_stride == stride
            terms = model.loss(model.plan(batch), batch)
            terms["loss"].backward()
            assert torch.isfinite(terms["loss"]) and model.backbone.lidar_encoder.conv1.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="lidar_output_stride: 12 is not one of 8, 16, 32"):
        create_model("transfuser", profile="tiny", lidar_output_stride=12)
