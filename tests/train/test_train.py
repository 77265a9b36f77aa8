import importlib
import itertools
import json

import pytest
import torch

from dad3dheads.train import DAD3DLightning, load_config
from tests.helpers import SMALL_MODEL

SMALL = [
    *SMALL_MODEL,
    "data.batch_size=4",
    "data.num_workers=0",
    "trainer.max_epochs=1",
    "trainer.log_every_n_steps=1",
]


def test_config_yaml_overrides_and_errors(tmp_path):
    cfg = load_config("configs/mobile.yaml", ["trainer.max_epochs=5", "optim.lr=3e-4"])
    assert (
        cfg.trainer.max_epochs == 5
        and cfg.optim.lr == 3e-4
        and cfg.model.encoder == "mobilenetv2_100"
    )
    with pytest.raises(ValueError, match="unknown keys \\['lrr'\\]"):
        load_config("configs/mobile.yaml", ["optim.lrr=1"])
    with pytest.raises(ValueError, match=r"section\.key=value"):
        load_config(None, ["epochs=3"])
    (tmp_path / "bad.yaml").write_text("model: [1, 2")
    with pytest.raises(ValueError, match=r"bad\.yaml: invalid YAML"):
        load_config(tmp_path / "bad.yaml")
    with pytest.raises(ValueError, match="multiple of 32"):
        load_config(None, ["model.image_size=100"])
    with pytest.raises(ValueError, match="rotation_frame"):
        load_config(None, ["model.rotation_frame=world"])
    with pytest.raises(ValueError, match="heatmap_prior"):
        load_config(None, ["model.heatmap_prior=2"])
    with pytest.raises(ValueError, match="head_dropout"):
        load_config(None, ["model.head_dropout=1"])
    with pytest.raises(ValueError, match="pool_grid"):
        load_config(None, ["model.pool_grid=0"])
    with pytest.raises(ValueError, match=r"data\.real_flip must be in \[0, 1\], got '1\.5'"):
        load_config(None, ["data.real_flip=1.5"])


@pytest.mark.parametrize(
    "key",
    [
        "model.anchor_head",
        "model.fold_encoder_bn",
        "loss.anchor",
        "loss.smooth_reprojection",
        "data.aug_flip",
        "data.oversample",
        "data.low_res_size",
    ],
)
def test_removed_settings_are_unknown_keys(key):
    """Settings that lost their experiments are gone: a file, an override or a checkpoint
    config that names one is refused, naming the key and where it came from."""
    from dad3dheads.train.config import build_config

    section, _, name = key.partition(".")
    with pytest.raises(ValueError, match=rf"^override '{key}=0': unknown keys \['{name}'\]"):
        load_config(None, [f"{key}=0"])
    with pytest.raises(ValueError, match=rf"^checkpoint config: unknown keys \['{name}'\] in"):
        build_config({section: {name: 0}}, "checkpoint config")


def test_shipped_checkpoints_configs_build_and_their_networks_load():
    """Every shipped model's saved config builds as it is, and its network loads through
    the model config; the defaults are the default model's network."""
    from dad3dheads.inference.default_model import default_checkpoint
    from dad3dheads.model.checkpoint import load_model, read_checkpoint
    from dad3dheads.model.config import ModelConfig
    from dad3dheads.train.config import build_config

    files = sorted(default_checkpoint().parent.glob("*.pt"))
    assert len(files) >= 3
    for path in files:
        build_config(read_checkpoint(path)["dad3d"]["config"], str(path))
        assert load_model(path).cfg.image_size in (96, 128)
    shipped = load_model(default_checkpoint()).cfg
    network = set(ModelConfig.model_fields) - {"pretrained", "init_from"}
    assert {k: getattr(shipped, k) for k in network} == {
        k: getattr(ModelConfig(), k) for k in network
    }


def test_configured_learning_rate_is_applied():
    cfg = load_config(None, [*SMALL, "optim.lr=0.00037", "optim.plateau_factor=0.5"])
    module = DAD3DLightning(cfg.to_dict())
    conf = module.configure_optimizers()
    opt = conf["optimizer"]
    assert isinstance(opt, torch.optim.Adam)
    assert opt.param_groups[0]["lr"] == pytest.approx(0.00037)
    assert conf["lr_scheduler"]["scheduler"].factor == 0.5
    n_params = sum(p.numel() for g in opt.param_groups for p in g["params"])
    assert n_params == sum(p.numel() for p in module.net.parameters())


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """One small training run through the CLI (shared by the end-to-end tests below):
    the synthetic dataset, the CLI's return code and the run folder."""
    from types import SimpleNamespace

    from dad3dheads.cli.main import main
    from dad3dheads.synth import SynthConfig, synthesize

    tmp = tmp_path_factory.mktemp("train_e2e")
    synthesize(
        tmp / "d",
        {"train": 8, "val": 4},
        SynthConfig(width=96, height=96, antialias=1),
        progress=False,
    )
    out = tmp / "run"
    # the mobile preset's options
    view = ["model.rotation_frame=view", "model.heatmap_prior=0.01", "loss.mesh_landmarks=0.1"]
    # the wall-clock schedule needs Lightning's timer (trainer.max_time_minutes)
    view += ["optim.schedule=cosine_time", "trainer.max_time_minutes=30"]
    view += ["optim.ema_decay=0.9"]  # validation and predict-dataset use the average
    view += ["data.aug_zoom=0.1"]  # the per-sample pipeline's batches, zoomed as cached ones
    rc = main(
        [
            "train",
            *SMALL,
            *view,
            f"data.root={tmp / 'd'}",
            f"trainer.out_dir={out}",
            "--no-progress",
        ]
    )
    return SimpleNamespace(rc=rc, data=tmp / "d", out=out, last=out / "checkpoints" / "last.ckpt")


@pytest.fixture(scope="module")
def submission(trained_run, tmp_path_factory):
    """``predict-dataset`` of the trained run on the validation split: (return code, path)."""
    from dad3dheads.cli.main import main

    sub = tmp_path_factory.mktemp("train_sub") / "sub.json"
    rc = main(
        [
            "predict-dataset",
            "--checkpoint",
            str(trained_run.last),
            "--dataset",
            str(trained_run.data),
            "--split",
            "val",
            "--out",
            str(sub),
        ]
    )
    return rc, sub


@pytest.fixture(scope="module")
def checkpoint(trained_run):
    """The run's ``last.ckpt``, loaded once."""
    return torch.load(trained_run.last, weights_only=False)


#: a weight of the parameter head, compared between the trained and averaged nets
HEAD_WEIGHT = "params_head.3.weight"


def test_train_cli_exits_zero(trained_run):
    assert trained_run.rc == 0


def test_checkpoint_records_head_model_config_and_view_heads(checkpoint):
    ckpt = checkpoint
    assert ckpt["dad3d"]["head_model"] == "open" and ckpt["dad3d"]["head_model_sha256"]
    assert ckpt["dad3d"]["config"]["model"]["encoder"] == "resnet18"
    assert ckpt["dad3d"]["config"]["model"]["rotation_frame"] == "view"
    assert any(k.startswith("model.net.focal_head.") for k in ckpt["state_dict"])


def test_checkpoint_loads_the_averaged_weights_unless_told_not_to(trained_run, checkpoint):
    from dad3dheads.model.checkpoint import load_model as load_checkpoint

    ckpt = checkpoint
    ema = ckpt["dad3d"]["ema_state_dict"]
    assert ckpt["dad3d"]["ema"]["updates"] == 2  # 8 images, batch 4, one epoch
    averaged = load_checkpoint(trained_run.last).net.state_dict()
    trained = load_checkpoint(trained_run.last, ema=False).net.state_dict()
    w = HEAD_WEIGHT
    assert torch.equal(averaged[w], ema[w]) and torch.equal(
        trained[w], ckpt["state_dict"]["model.net." + w]
    )
    assert not torch.equal(averaged[w], trained[w])


def test_exported_model_keeps_the_averaged_weights_and_its_label(trained_run, checkpoint, tmp_path):
    from dad3dheads.model.checkpoint import export_model
    from dad3dheads.model.checkpoint import load_model as load_checkpoint

    ema = checkpoint["dad3d"]["ema_state_dict"]
    w = HEAD_WEIGHT
    slim = export_model(trained_run.last, tmp_path / "slim.pt", "test")
    slim_ckpt = torch.load(slim, weights_only=False)
    assert slim_ckpt["dad3d"]["weights"] == "ema" and "ema_state_dict" not in slim_ckpt["dad3d"]
    assert torch.equal(load_checkpoint(slim).net.state_dict()[w], ema[w])
    assert torch.equal(load_checkpoint(slim, ema=True).net.state_dict()[w], ema[w])
    again = export_model(slim, tmp_path / "slim2.pt", "test")  # a slim copy stays labelled
    assert torch.load(again, weights_only=False)["dad3d"]["weights"] == "ema"


def test_training_logs_the_view_terms_and_saves_its_config(trained_run):
    (log,) = trained_run.out.glob("logs/*/metrics.csv")
    header = log.read_text().splitlines()[0].split(",")
    for term in ("train/focal", "train/mesh_landmarks", "val/pose_error_view", "val/pose_error"):
        assert term in header
    assert json.loads((trained_run.out / "config.json").read_text())["model"]["image_size"] == 64


def test_predict_dataset_writes_one_entry_per_sample(submission):
    rc, sub = submission
    assert rc == 0
    entries = json.loads(sub.read_text())
    assert len(entries) == 4
    e = next(iter(entries.values()))
    assert len(e["68_landmarks_2d"]) == 68 and len(e["7_landmarks_3d"]) == 7


def test_benchmark_scores_the_submission_strictly(trained_run, submission):
    from dad3dheads.cli.main import main

    _, sub = submission
    assert (
        main(
            [
                "benchmark",
                "score",
                "--dataset",
                str(trained_run.data),
                "--split",
                "val",
                "--submission",
                str(sub),
                "--head-model",
                "open",
                "--strict",
                "--workers",
                "1",
            ]
        )
        == 0
    )


@pytest.mark.slow
def test_overfitting_16_samples_drives_landmark_error_down(tmp_path):
    import lightning as L

    from dad3dheads.synth import SynthConfig, synthesize
    from dad3dheads.train import DAD3DDataModule

    synthesize(
        tmp_path / "d",
        {"train": 16, "val": 16},
        SynthConfig(width=96, height=96, antialias=1),
        progress=False,
    )
    cfg = load_config(
        None,
        [
            *SMALL,
            f"data.root={tmp_path / 'd'}",
            "data.val_split=train",
            "data.batch_size=16",
            "trainer.max_epochs=150",
            "optim.lr=0.0005",
            "optim.plateau_patience=1000",
            f"trainer.out_dir={tmp_path / 'r'}",
        ],
    )
    module = DAD3DLightning(cfg.to_dict())
    dm = DAD3DDataModule(cfg)
    trainer = L.Trainer(
        max_epochs=150,
        enable_progress_bar=False,
        logger=False,
        enable_checkpointing=False,
        num_sanity_val_steps=0,
    )
    trainer.fit(module, datamodule=dm)
    metrics = trainer.callback_metrics
    # eval mode on the same 16 images: the landmark L1 (fraction of the crop) falls from
    # ~0.2 at initialisation to ~0.02 (about 1 px at 64 px), the pose error below ~0.2
    assert float(metrics["val/landmarks"]) < 0.03
    assert float(metrics["val/pose_error"]) < 0.3


def test_cosine_schedule_warms_up_then_decays_to_the_floor():
    from dad3dheads.train.module import cosine_with_warmup

    f = cosine_with_warmup(total=100, warmup=10, floor=0.01)
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0)
    assert f(10) == pytest.approx(1.0) and f(55) == pytest.approx(0.505)
    assert f(100) == pytest.approx(0.01) and f(1000) == pytest.approx(0.01)
    values = [f(s) for s in range(10, 101)]
    assert all(a >= b for a, b in itertools.pairwise(values))
    with pytest.raises(ValueError, match=r"optim\.schedule"):
        load_config(None, ["optim.schedule=step"])


def test_time_cosine_schedule_follows_the_clock_not_the_step():
    from dad3dheads.train.module import cosine_over_time

    clock = [0.0]
    f = cosine_over_time(lambda: clock[0], budget_s=100.0, warmup=10, floor=0.01)
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0)
    clock[0] = 50.0  # half the budget: half-way down, whatever the step count
    assert f(20) == pytest.approx(0.505) and f(5000) == pytest.approx(0.505)
    clock[0] = 100.0
    assert f(30) == pytest.approx(0.01)
    clock[0] = 130.0  # past the budget (the final validation): stays at the floor
    assert f(40) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="max_time_minutes"):
        load_config(None, ["optim.schedule=cosine_time"])
    cfg = load_config(None, ["optim.schedule=cosine_time", "trainer.max_time_minutes=5"])
    assert cfg.optim.schedule == "cosine_time"


def test_ema_callback_averages_float_weights_and_swaps_them_in_for_validation():
    from types import SimpleNamespace

    from dad3dheads.train.ema import EMA_KEY, NetEMA

    torch.manual_seed(0)
    pl = SimpleNamespace(net=torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2)))
    trainer = SimpleNamespace(state=SimpleNamespace(fn="fit"))
    cb = NetEMA(0.5)
    cb.on_fit_start(trainer, pl)
    weight = pl.net[0].weight
    expected = weight.detach().clone()
    for n in range(12):
        with torch.no_grad():
            weight.add_(torch.randn_like(weight))
            pl.net[1].num_batches_tracked += 1
        d = min(0.5, (1 + n) / (10 + n))  # the warm-up of the decay, then 0.5
        expected = d * expected + (1 - d) * weight.detach()
        cb.on_train_batch_end(trainer, pl, None, None, n)
    assert cb.shadow is not None and "1.num_batches_tracked" not in cb.shadow
    assert torch.allclose(cb.shadow["0.weight"], expected, atol=1e-6)
    assert "1.running_mean" in cb.shadow
    trained = weight.detach().clone()
    cb.on_validation_epoch_start(trainer, pl)
    assert torch.allclose(weight, expected, atol=1e-6)
    cb.on_validation_epoch_end(trainer, pl)
    assert torch.equal(weight, trained)
    checkpoint: dict = {}
    cb.on_save_checkpoint(trainer, pl, checkpoint)
    assert checkpoint["dad3d"]["ema"] == {"decay": 0.5, "updates": 12}
    resumed = NetEMA(0.5)
    resumed.on_load_checkpoint(trainer, pl, checkpoint)
    resumed.on_fit_start(trainer, pl)
    assert resumed.updates == 12
    assert torch.equal(resumed.shadow["0.weight"], checkpoint["dad3d"][EMA_KEY]["0.weight"])
    with pytest.raises(ValueError, match="ema_decay"):
        NetEMA(1.0)
    with pytest.raises(ValueError, match="ema_decay"):
        load_config(None, ["optim.ema_decay=1.5"])


def test_init_from_starts_the_network_from_a_checkpoint(tmp_path, monkeypatch):
    """``model.init_from``: ``dad3d train`` starts from a checkpoint's network weights
    (fine-tuning); a checkpoint of another network is an error naming the file."""
    import lightning as L

    from dad3dheads.train import fit as fit_fn
    from dad3dheads.train.fit import init_weights

    cfg = load_config(None, SMALL)
    torch.manual_seed(1)
    source = DAD3DLightning(cfg.to_dict())
    ckpt = {"state_dict": source.state_dict()}
    source.on_save_checkpoint(ckpt)
    path = tmp_path / "source.ckpt"
    torch.save(ckpt, path)
    torch.manual_seed(2)
    target = DAD3DLightning(cfg.to_dict())
    w = "params_head.0.weight"
    assert not torch.equal(target.net.state_dict()[w], source.net.state_dict()[w])
    init_weights(target, path)
    for k, v in source.net.state_dict().items():
        assert torch.equal(target.net.state_dict()[k], v), k

    seen = {}
    monkeypatch.setattr(L.Trainer, "fit", lambda self, module, **kw: seen.setdefault("m", module))
    # no dataset here, and the stubbed Trainer.fit writes no checkpoint
    fit_module = importlib.import_module("dad3dheads.train.fit")  # not the package's fit()
    monkeypatch.setattr(fit_module, "check_training_batches", lambda *a, **k: 0)
    over = [*SMALL, f"model.init_from={path}", f"trainer.out_dir={tmp_path / 'run'}"]
    with pytest.raises(ValueError, match="training ended without writing a checkpoint"):
        fit_fn(load_config(None, over), progress=False)
    assert torch.equal(seen["m"].net.state_dict()[w], source.net.state_dict()[w])
    other = DAD3DLightning(load_config(None, [*SMALL, "model.num_shape=12"]).to_dict())
    with pytest.raises(ValueError, match=r"source\.ckpt: model\.init_from was trained with"):
        init_weights(other, path)


def test_every_bad_value_is_reported_each_with_its_source(tmp_path):
    """pydantic checks all values at once: each problem is one part of the message, named
    by its dotted key and by the file or the override it came from."""
    path = tmp_path / "exp.yaml"
    path.write_text("data:\n  batch_size: 0\n  cahce: true\n")
    with pytest.raises(ValueError) as info:
        load_config(path, ["optim.lr=fast"])
    message = str(info.value)
    assert message.startswith(f"{path}: data.batch_size must be >= 1, got 0; ")
    assert "; override 'optim.lr=fast': optim.lr must be a number, got 'fast'; " in message
    assert f"; {path}: unknown keys ['cahce'] in 'data'; known: ['aug_color'," in message
