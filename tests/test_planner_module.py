"""The shared PlannerModule: registry, validation through Lightning equals `mapworld score`."""

import json

import lightning as L
import pytest
import torch

import mapworld
from mapworld.data.contract import ContractError
from mapworld.data.datamodule import DrivingDataModule, WorldSource
from mapworld.data.world import WorldConfig
from mapworld.scoring import score_planner

N = 16


def test_registry_lists_and_creates():
    assert {"human", "constant_velocity", "pdm_closed"} <= set(mapworld.list_models())
    assert mapworld.list_models("pdm_*") == ["pdm_closed"]
    with pytest.raises(ValueError, match=r"unknown model 'transfusr'; registered: .*constant_velocity"):
        mapworld.create_model("transfusr")


def test_class_path_resolves_to_the_registered_class_or_names_itself():
    from mapworld.models.registry import class_at, registered_name

    cls = class_at("mapworld.models.reference.ConstantVelocity")
    assert registered_name(cls) == "constant_velocity"
    for bad in ("mapworld.models.NoSuchPlanner", "nosuchpackage.Planner", "Planner"):
        with pytest.raises(ValueError, match=f"class_path '{bad}': no such class"):
            class_at(bad)


@pytest.mark.parametrize("name", ["constant_velocity", "human"])
def test_validate_and_test_run_the_metric_suite_like_mapworld_score(name, tmp_path):
    dm = DrivingDataModule(WorldSource(WorldConfig(val_size=N), profile="tiny"), batch_size=8, test_split="val")
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        default_root_dir=tmp_path)
    [logged] = trainer.validate(mapworld.create_model(name), datamodule=dm, verbose=False)
    reference = score_planner(name, "val", N, batch_size=8, workers=0)
    for key in ("pdms", "v1_ttc", "ol_l2_at_3s", "mm_coverage"):
        assert logged[f"val/{key}"] == pytest.approx(reference[key], abs=1e-4), key
    assert "val/epdms" not in logged and "val/v2_ec" not in logged  # validation scores PDMS alone
    [tested] = trainer.test(mapworld.create_model(name), datamodule=dm, verbose=False)
    for key in ("pdms", "epdms", "v1_ttc", "v2_ec", "ol_l2_at_3s", "mm_coverage"):
        assert tested[f"test/{key}"] == pytest.approx(reference[key], abs=1e-4), key
    summary = json.loads((tmp_path / "val_scores" / "summary.json").read_text())
    assert summary["scenes"] == N and summary["pdms"] == pytest.approx(reference["pdms"], abs=1e-4)
    rows = (tmp_path / "val_scores" / "per_scene.csv").read_text().splitlines()
    assert len(rows) == N + 1 and rows[0].startswith("token,scenario_type,v1_nc")
    images = sorted((tmp_path / "bev" / "epoch_000").glob("*.png"))
    # the first 4 scenes, named by scenario type and token
    assert [p.stem for p in images] == sorted(f"{r.split(',')[1]}_{r.split(',')[0]}" for r in rows[1:5])


def test_bev_image_draws_the_plan_over_the_scene():
    import numpy as np

    from mapworld.data.world import EmbeddedWorld
    from mapworld.viz import plan_panel, scene_panel

    sample = EmbeddedWorld(WorldConfig(), "tiny").sample("val", 0)
    plan = np.stack([np.arange(1, 9) * 5.0, np.zeros(8), np.zeros(8)], 1)
    modes = np.stack([plan, plan + np.array([0.0, 3.0, 0.0])])
    base, drawn = scene_panel(sample, 1.0), plan_panel(sample, plan, modes, np.array([0.7, 0.3]))
    assert drawn.shape == base.shape
    changed = np.any(drawn != base, axis=-1)
    red = (drawn[..., 2] > 200) & (drawn[..., 0] < 80) & (drawn[..., 1] < 80)
    assert changed.sum() > 100 and red.sum() > 50  # the plan is drawn in red


def test_predict_returns_tokens_with_trajectories(tmp_path):
    dm = DrivingDataModule(WorldSource(WorldConfig(test_size=8), profile="tiny"), batch_size=4)
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        default_root_dir=tmp_path)
    out = trainer.predict(mapworld.create_model("constant_velocity"), datamodule=dm)
    assert sum(len(o["token"]) for o in out) == 8 and out[0]["trajectory"].shape == (4, 8, 3)


def _tiny_dm(**sizes):
    return DrivingDataModule(WorldSource(WorldConfig(**sizes), profile="tiny"), batch_size=4)


def test_checkpoint_round_trip_gives_identical_predictions(tmp_path):
    import torch

    from mapworld.models.ego_mlp import EgoStatusMLP

    L.seed_everything(0)
    model = mapworld.create_model("ego_mlp", hidden_dim=32, lr=1e-3)
    dm = _tiny_dm(train_size=16, val_size=4, test_size=8)
    trainer = L.Trainer(accelerator="cpu", max_steps=3, logger=False, enable_progress_bar=False,
                        limit_val_batches=0, default_root_dir=tmp_path, enable_checkpointing=False)
    trainer.fit(model, datamodule=dm)
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    loaded = EgoStatusMLP.load_from_checkpoint(path)
    batch = next(iter(dm.test_dataloader()))
    model.eval(), loaded.eval()
    with torch.no_grad():
        assert torch.equal(model.plan(batch)["trajectory"], loaded.plan(batch)["trajectory"])


def test_a_non_finite_loss_stops_with_the_step_and_terms():
    import math

    model = mapworld.create_model("ego_mlp", hidden_dim=16)
    dm = _tiny_dm(train_size=4)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    with torch.no_grad():
        model.mlp[0].weight[0, 0] = math.nan  # a diverged model: valid input, non-finite loss
    with pytest.raises(FloatingPointError, match=r"non-finite loss at step 0: loss=nan, trajectory_l1=nan"):
        model.training_step(batch, 0)
    # a NaN in the batch itself is bad input: the contract names the key before anything runs
    batch["targets"]["trajectory"][0, 0, 0] = math.nan
    with pytest.raises(ContractError, match=r"targets\.trajectory: contains NaN or inf"):
        mapworld.create_model("ego_mlp", hidden_dim=16).training_step(batch, 0)


def test_resuming_mid_epoch_ends_with_the_same_weights(tmp_path):
    import torch
    from lightning.pytorch.callbacks import ModelCheckpoint

    def dm():
        return DrivingDataModule(WorldSource(WorldConfig(train_size=48, val_size=4), profile="tiny"), batch_size=4,
                                 seed=3)

    class Interrupt(L.Callback):
        def on_train_batch_end(self, trainer, *_):
            if trainer.global_step == 7:
                trainer.should_stop = True

    def run(steps, callbacks=(), ckpt_path=None):
        L.seed_everything(0)
        # a warm-up + cosine schedule, so the resumed run must also restore the scheduler's step
        model = mapworld.create_model("ego_mlp", hidden_dim=32, lr=1e-3, lr_schedule="cosine", warmup_steps=3)
        trainer = L.Trainer(accelerator="cpu", max_steps=steps, logger=False, enable_progress_bar=False,
                            limit_val_batches=0, default_root_dir=tmp_path, callbacks=list(callbacks),
                            enable_checkpointing=bool(callbacks), deterministic=True)
        trainer.fit(model, datamodule=dm(), ckpt_path=ckpt_path)
        return model

    straight = run(18)  # 12 batches per epoch: 1.5 epochs
    run(18, [ModelCheckpoint(dirpath=tmp_path / "ck", every_n_train_steps=7), Interrupt()])  # stops mid-epoch
    [ckpt] = list((tmp_path / "ck").glob("*.ckpt"))
    resumed = run(18, [ModelCheckpoint(dirpath=tmp_path / "ck2")], ckpt_path=ckpt)
    diff = max((p - q).abs().max().item() for p, q in zip(straight.parameters(), resumed.parameters(), strict=True))
    assert diff <= 1e-6
    assert not torch.equal(straight.mlp[0].weight, mapworld.create_model("ego_mlp", hidden_dim=32).mlp[0].weight)


def test_lr_schedule_warms_up_then_decays_to_zero_and_unknown_schedules_are_refused():
    from mapworld.models.planner import lr_factor

    assert [lr_factor(s, 10, 2, "cosine") for s in (0, 1)] == [0.5, 1.0]
    assert lr_factor(2, 10, 2, "cosine") == pytest.approx(1.0) and lr_factor(6, 10, 2, "cosine") == pytest.approx(0.5)
    assert lr_factor(10, 10, 2, "cosine") == pytest.approx(0.0)
    assert lr_factor(9, 10, 2, "constant") == 1.0 and lr_factor(0, 10, 4, "constant") == 0.25
    with pytest.raises(ValueError, match="lr_schedule: unknown schedule 'step'"):
        mapworld.create_model("ego_mlp", lr_schedule="step")


def test_a_run_without_an_end_warms_up_by_steps_and_refuses_a_cosine_schedule():
    import lightning as L

    def optimiser_of(**options):
        model = mapworld.create_model("ego_mlp", **options)
        model.trainer = L.Trainer(max_epochs=-1, logger=False, enable_checkpointing=False)
        model.trainer.fit_loop.max_batches = float("inf")
        model.trainer.strategy.connect(model)
        return model.configure_optimizers()

    warm = optimiser_of(warmup_steps=4)["lr_scheduler"]["scheduler"]
    assert warm.get_last_lr()[0] == pytest.approx(1e-4 / 4)
    with pytest.raises(ValueError, match="need a run of known length: set trainer.max_steps"):
        optimiser_of(lr_schedule="cosine")


def test_adam_runs_fused_unless_lightning_clips_its_mixed_precision_gradients():
    import lightning as L

    def optimiser_of(**trainer_options):
        model = mapworld.create_model("ego_mlp")  # constant lr, no warm-up: the bare optimiser
        model.trainer = L.Trainer(accelerator="cpu", logger=False, enable_checkpointing=False, **trainer_options)
        return model.configure_optimizers()

    assert optimiser_of().defaults["fused"] is True
    assert optimiser_of(gradient_clip_val=1.0).defaults["fused"] is True  # full precision: Lightning clips it
    assert optimiser_of(precision="bf16-mixed").defaults["fused"] is True
    assert optimiser_of(precision="bf16-mixed", gradient_clip_val=1.0).defaults["fused"] is False
    # the fused update is Adam's: one step from the same state moves the weights as the per-tensor loop does
    model, copy = mapworld.create_model("ego_mlp"), mapworld.create_model("ego_mlp")
    copy.load_state_dict(model.state_dict())
    for m in (model, copy):
        for p in m.parameters():
            p.grad = torch.linspace(-1, 1, p.numel()).reshape(p.shape)
    torch.optim.Adam(model.parameters(), lr=1e-3, fused=True).step()
    torch.optim.Adam(copy.parameters(), lr=1e-3, fused=False).step()
    assert max((p - q).abs().max().item() for p, q in zip(model.parameters(), copy.parameters(), strict=True)) < 1e-6
