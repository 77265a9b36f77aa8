import pytest
import torch

from dad3dheads.headmodel import HeadModelLayer, load_head_model
from dad3dheads.model import DAD3DNet, ParameterSpec, decode

SPEC = ParameterSpec.for_head_model(20, 10)


def test_spec_round_trip_and_release_permutation():
    spec = ParameterSpec.for_head_model(300, 100)
    assert spec.size == 413
    v = torch.randn(3, spec.size)
    p = spec.unpack(v)
    assert p.shape.shape == (3, 300) and p.rotation.shape == (3, 6) and p.scale.shape == (3, 1)
    torch.testing.assert_close(spec.pack(p), v)
    # the release packs rotation before jaw
    release = ("shape", "expression", "rotation", "jaw", "translation", "scale")
    theirs = torch.cat([getattr(p, n) for n in release], dim=1)
    torch.testing.assert_close(theirs[:, spec.permutation_from(release)], v)
    with pytest.raises(ValueError, match="413"):
        spec.unpack(torch.zeros(2, 400))


@pytest.mark.parametrize(
    ("encoder", "focal", "pool_grid"),
    [
        ("resnet18", False, 1),
        ("mobilenetv2_100", False, 1),
        ("resnet18", True, 2),
        ("mobilenetv2_100", True, 1),
        ("mobilenetv2_100", True, 2),
    ],
)
def test_forward_backward_every_parameter_gets_a_gradient(encoder, focal, pool_grid):
    torch.manual_seed(0)
    net = DAD3DNet(
        SPEC,
        encoder,
        feature_size=32,
        bifpn_blocks=1,
        predict_focal=focal,
        pool_grid=pool_grid,
    )
    assert (net.pool_reduce is None) == (pool_grid == 1)
    x = torch.randn(2, 3, 64, 64)
    out = net(x)
    assert out.params.shape == (2, SPEC.size)
    assert out.landmarks.shape == (2, 68, 2) and out.heatmaps.shape == (2, 68, 16, 16)
    assert all(torch.isfinite(t).all() for t in (out.params, out.landmarks, out.heatmaps))
    loss = out.params.square().mean() + out.landmarks.mean() + out.heatmaps.square().mean()
    if focal:
        assert out.log_focal.shape == (2, 1)
        loss = loss + out.log_focal.square().mean()
    else:
        assert out.log_focal is None
    loss.backward()
    missing = [
        n
        for n, p in net.named_parameters()
        if p.requires_grad and (p.grad is None or not torch.isfinite(p.grad).all())
    ]
    assert missing == []
    zero = [n for n, p in net.named_parameters() if p.grad.abs().sum() == 0]
    assert zero == []


def test_model_config_of_a_checkpoint_names_the_file_the_key_and_the_value():
    from dad3dheads.model.config import ModelConfig, model_config_from_dict

    assert model_config_from_dict({"encoder": "resnet18"}, "a.pt") == ModelConfig(
        encoder="resnet18"
    )
    # values of the right kind are read as the YAML file's would be
    cfg = model_config_from_dict({"image_size": 96.0, "num_shape": "none"}, "a.pt")
    assert cfg.image_size == 96 and cfg.num_shape is None
    for raw, message in [
        ({"fold_encoder_bn": False}, r"^a\.pt: unknown model settings \['fold_encoder_bn'\]"),
        ({"anchor_head": False}, r"unknown model settings \['anchor_head'\]"),
        (
            {"image_size": 100},
            r"^a\.pt: model\.image_size must be a multiple of 32, >= 32, got 100",
        ),
        ({"rotation_head": "on"}, r"model\.rotation_head must be a boolean .*, got 'on'"),
        ({"pool_grid": True}, r"model\.pool_grid must be an integer, got True"),
        ({"heatmap_prior": 1.5}, r"model\.heatmap_prior must be in \(0, 1\) or null, got 1\.5"),
        ({"rotation_frame": "world"}, r"model\.rotation_frame must be 'camera' or 'view'"),
        ([1], r"^a\.pt: the model config must be a mapping, got list"),
    ]:
        with pytest.raises(ValueError, match=message):
            model_config_from_dict(raw, "a.pt")


def test_shipped_checkpoints_name_no_machine_paths():
    """No folder of the machine a shipped model was trained on (absolute paths, /tmp,
    home folders) is in its metadata."""
    from dad3dheads.inference.default_model import default_checkpoint
    from dad3dheads.model.checkpoint import machine_paths, read_checkpoint

    files = sorted(default_checkpoint().parent.glob("*.pt"))
    assert len(files) >= 3
    for path in files:
        assert machine_paths(read_checkpoint(path)["dad3d"]) == [], path


def test_exports_reduce_machine_paths_to_file_names(tmp_path):
    from dad3dheads.model.checkpoint import machine_paths, without_machine_paths

    config = {
        "data": {"root": "/home/me/data/mix", "real_train": "/a/x.json,rel/y.json"},
        "model": {"head_model": "flame:/opt/flame.pkl", "init_from": "C:\\runs\\best.ckpt"},
        "trainer": {"out_dir": "runs/mobile", "devices": [0, 1]},
    }
    out = without_machine_paths(config)
    assert out["data"] == {"root": "mix", "real_train": "x.json,rel/y.json"}
    assert out["model"] == {"head_model": "flame:/opt/flame.pkl", "init_from": "best.ckpt"}
    assert out["trainer"] == config["trainer"]
    # the head model's file is needed to load the network, so it stays (and is reported)
    assert machine_paths(out) == ["model.head_model: flame:/opt/flame.pkl"]
    assert len(machine_paths(config)) == 4


def test_heatmap_prior_sets_the_initial_heatmap_probability():
    torch.manual_seed(0)
    net = DAD3DNet(SPEC, "resnet18", feature_size=32, bifpn_blocks=1, heatmap_prior=0.01).eval()
    with torch.no_grad():
        p = torch.sigmoid(net(torch.randn(2, 3, 64, 64)).heatmaps)
    assert 0.002 < float(p.mean()) < 0.05  # the default init gives about 0.5
    with pytest.raises(ValueError, match="heatmap_prior"):
        DAD3DNet(SPEC, "resnet18", feature_size=32, bifpn_blocks=1, heatmap_prior=1.5)


def test_grid_pooling_widens_the_heads_and_sees_where_features_are():
    torch.manual_seed(0)
    net = DAD3DNet(SPEC, "mobilenetv2_100", feature_size=16, bifpn_blocks=1, pool_grid=2)
    first = net.params_head[0]
    assert isinstance(first, torch.nn.Linear) and first.in_features == 64 * 2 * 2
    net.eval()
    y = torch.randn(1, net.channels[3], 2, 2)
    assert net.pool_reduce is not None
    with torch.no_grad():
        a, b = net.pool(y), net.pool(y.flip(-1))
    assert a.shape == (1, 64 * 2 * 2)
    # the same features in mirrored places: the mean pooling could not tell them apart
    assert not torch.allclose(a, b)
    with pytest.raises(ValueError, match="pool_grid"):
        DAD3DNet(SPEC, "mobilenetv2_100", feature_size=16, bifpn_blocks=1, pool_grid=0)


def test_rotation_head_owns_the_rotation_slice_and_every_weight_trains():
    torch.manual_seed(0)
    kw = dict(feature_size=16, bifpn_blocks=1, pool_grid=2, head_dropout=0.0)
    net = DAD3DNet(SPEC, "mobilenetv2_100", rotation_head=True, **kw)
    rot = SPEC.slices()["rotation"]
    assert net.rotation_head is not None and net.rotation_head[-1].out_features == 6
    assert net.params_head[-1].out_features == SPEC.size - 6
    seen = {}
    net.params_head.register_forward_hook(lambda m, i, o: seen.update(pooled=i[0], shared=o))
    x = torch.randn(2, 3, 64, 64)
    out = net(x)
    assert out.params.shape == (2, SPEC.size)
    with torch.no_grad():
        torch.testing.assert_close(out.params[:, rot], net.rotation_head(seen["pooled"]))
    shared = seen["shared"].detach()
    torch.testing.assert_close(out.params[:, : rot.start].detach(), shared[:, : rot.start])
    torch.testing.assert_close(out.params[:, rot.stop :].detach(), shared[:, rot.start :])
    # a loss on the rotation alone trains the rotation head, not the shared head's last layer
    out.params[:, rot].square().sum().backward()
    assert net.rotation_head[-1].weight.grad.abs().sum() > 0
    shared_grad = net.params_head[-1].weight.grad
    assert shared_grad is None or not shared_grad.any()
    net.zero_grad(set_to_none=True)
    out = net(x)
    (out.params.square().mean() + out.landmarks.mean() + out.heatmaps.square().mean()).backward()
    assert [n for n, p in net.named_parameters() if p.grad is None or p.grad.abs().sum() == 0] == []


@pytest.mark.parametrize(("dropout", "same"), [(0.0, True), (0.3, False)])
def test_head_dropout_is_what_makes_training_passes_differ(dropout, same):
    torch.manual_seed(0)
    net = DAD3DNet(SPEC, "resnet18", feature_size=16, bifpn_blocks=1, head_dropout=dropout)
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        a, b = net(x).params, net(x).params  # train mode
    assert torch.equal(a, b) == same


@pytest.mark.parametrize("pool_grid", [1, 2])
def test_batch_equals_single_samples_in_eval_mode(pool_grid):
    torch.manual_seed(1)
    net = DAD3DNet(SPEC, "resnet18", feature_size=32, bifpn_blocks=1, pool_grid=pool_grid).eval()
    x = torch.randn(3, 3, 64, 64)
    with torch.no_grad():
        batch = net(x)
        singles = [net(x[i : i + 1]) for i in range(3)]
    for i, s in enumerate(singles):
        torch.testing.assert_close(batch.params[i], s.params[0], atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(batch.heatmaps[i], s.heatmaps[0], atol=1e-5, rtol=1e-4)


def test_decode_known_values():
    model = load_head_model("open")
    layer = HeadModelLayer(model, num_shape=20, num_expression=10, dtype=torch.float64)
    p = torch.zeros(1, SPEC.size, dtype=torch.float64)
    s = SPEC.slices()
    p[0, s["rotation"]] = torch.tensor(
        [1.0, 0, 0, 0, -1, 0], dtype=torch.float64
    )  # F = diag(1,-1,-1)
    v, crop, _ = decode(p, SPEC, layer, 256)
    torch.testing.assert_close(v[0], torch.as_tensor(model.v_template))
    posed = (v[0] + torch.tensor([0, 0, 0.05], dtype=torch.float64)) * torch.tensor([1.0, -1, -1])
    torch.testing.assert_close(crop[0, :, :2], (posed[:, :2] + 1) / 2 * 256)
