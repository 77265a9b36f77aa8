import json

import numpy as np
import pytest
import torch

from dad3dheads.data import (
    Annotation,
    DatasetFormatError,
    check_dataset,
    dataset_stats,
    iter_samples,
    plot_stats,
    prepare_dataset_dir,
    read_split,
    resolve_root,
    write_sample,
    write_split,
)
from dad3dheads.data.torch_dataset import DAD3DHeadsDataset, in_crop
from dad3dheads.geometry import CropTransform, project_to_image
from dad3dheads.headmodel import assets_from_model, load_head_model
from dad3dheads.preprocess import crop_image

ATTR = {
    "quality": "hq",
    "gender": "female",
    "expression": False,
    "age": "young",
    "occlusions": True,
    "pose": "sided",
    "standard light": True,
}


def pinhole(f, cx, cy, H):
    n, fa = 0.01, 10.0
    return np.array(
        [
            [f, 0, -cx, 0],
            [0, f, -(H - cy), 0],
            [0, 0, -(fa + n) / (fa - n), -2 * fa * n / (fa - n)],
            [0, 0, -1, 0],
        ]
    )


@pytest.fixture(scope="module")
def open_model():
    return load_head_model("open")


def make_dataset(root, model, n=3, split="train", size=(160, 120)):
    d = prepare_dataset_dir(root, [split])
    W, H = size
    recs = []
    for i in range(n):
        img = (np.random.default_rng(i).uniform(0, 255, (H, W, 3))).astype(np.uint8)
        MV = np.eye(4)
        MV[2, 3] = -0.9
        ann = Annotation(model.v_template, MV, pinhole(300.0, W / 2, H / 2, H))
        recs.append(write_sample(d, split, f"s{i}", img, ann, (40, 20, 80, 80), dict(ATTR)))
    write_split(d, split, recs)
    return d


def test_round_trip_and_layout(tmp_path, open_model):
    d = make_dataset(tmp_path, open_model)
    assert d == tmp_path / "DAD-3DHeadsDataset"
    assert resolve_root(tmp_path) == resolve_root(d) == d
    raw = json.loads((d / "train" / "train.json").read_text())
    assert raw[0]["img_path"] == "train/images/s0.png"
    assert raw[0]["annotation_path"] == "train/annotations/s0.json"
    assert raw[0]["attributes"]["standard light"] is True
    assert set(raw[0]) == {"item_id", "annotation_path", "img_path", "bbox", "attributes"}
    recs = read_split(tmp_path, "train")
    assert [r.item_id for r in recs] == ["s0", "s1", "s2"] and recs[0].attributes == ATTR
    pairs = list(iter_samples(tmp_path, "train", num_vertices=open_model.num_vertices))
    np.testing.assert_allclose(pairs[1][1].vertices, open_model.v_template, atol=1e-7)
    assert check_dataset(tmp_path, num_vertices=open_model.num_vertices) == ([], {"train": 3})
    with pytest.raises(DatasetFormatError, match="refusing to overwrite"):
        prepare_dataset_dir(tmp_path, ["train"])


def test_attribute_strings_are_accepted(tmp_path, open_model):
    d = make_dataset(tmp_path, open_model, n=1)
    raw = json.loads((d / "train" / "train.json").read_text())
    raw[0]["attributes"]["expression"] = "true"
    (d / "train" / "train.json").write_text(json.dumps(raw))
    assert read_split(d, "train")[0].attributes["expression"] is True


def test_check_reports_every_problem_with_its_file(tmp_path, open_model):
    d = make_dataset(tmp_path, open_model, n=6)
    ann = d / "train" / "annotations"
    text = (ann / "s0.json").read_text()
    (ann / "s0.json").write_text(text[: len(text) // 2])  # truncated
    raw = json.loads((ann / "s1.json").read_text())
    raw["vertices"] = raw["vertices"][:-5]  # wrong vertex count
    (ann / "s1.json").write_text(json.dumps(raw))
    (d / "train" / "images" / "s2.png").unlink()  # missing image
    raw = json.loads((ann / "s3.json").read_text())
    raw["model_view_matrix"][0][0] = float("nan")
    (ann / "s3.json").write_text(json.dumps(raw).replace("NaN", "NaN"))
    split = json.loads((d / "train" / "train.json").read_text())
    split[4]["bbox"] = [100, 50, 200, 200]  # outside the 160 x 120 image
    split[5]["attributes"]["pose"] = "upside-down"
    (d / "train" / "train.json").write_text(json.dumps(split))
    problems, counts = check_dataset(tmp_path, ["train"], open_model.num_vertices)
    text = "\n".join(str(p) for p in problems)
    assert counts == {"train": 6}
    assert "s0.json: invalid or truncated JSON" in text
    assert f"s1.json: {open_model.num_vertices - 5} vertices, the head model has" in text
    assert "s2.png: image file not found" in text
    assert "s3.json: 'model_view_matrix' contains non-finite numbers" in text
    assert "[s4]: bbox [100, 50, 200, 200] lies outside the 160x120 image" in text
    assert "[s5]: attribute 'pose' has value 'upside-down'" in text
    assert len(problems) == 6


def test_check_cli_exit_status(tmp_path, open_model, capsys):
    from dad3dheads.cli.main import main

    make_dataset(tmp_path, open_model, n=2)
    assert main(["dataset", "check", str(tmp_path), "--head-model", "open"]) == 0
    (tmp_path / "DAD-3DHeadsDataset" / "train" / "images" / "s1.png").write_bytes(b"junk")
    assert main(["dataset", "check", str(tmp_path / "DAD-3DHeadsDataset")]) == 1
    assert "s1.png: unreadable image" in capsys.readouterr().out
    assert main(["dataset", "check", str(tmp_path / "nothing")]) == 1


def test_stats(tmp_path, open_model):
    make_dataset(tmp_path, open_model, n=4)
    stats = dataset_stats(tmp_path)
    assert stats["train"]["attributes"]["pose"] == {"front": 0, "sided": 4, "atypical": 0}
    assert stats["train"]["attributes"]["standard light"] == {"true": 4, "false": 0}
    files = plot_stats(stats, tmp_path / "stats")
    assert all(p.stat().st_size > 0 for p in files)


def test_crop_image_samples_the_inverse_transform():
    H, W = 90, 120
    xx = np.tile(np.arange(W, dtype=np.float64), (H, 1))
    yy = np.tile(np.arange(H, dtype=np.float64)[:, None], (1, W))
    img = np.stack([xx, yy, np.zeros_like(xx)], -1).astype(np.uint8)  # value k at pixel k
    T = CropTransform(origin=(20.0, 10.0), scale=1.7, pad=(5.0, 12.0))
    out = crop_image(img, T, 64) * 255.0
    centres = np.arange(64) + 0.5
    xin = (centres - 5.0) / 1.7 + 20.0
    yin = (centres - 12.0) / 1.7 + 10.0
    ok = (xin > 0.5) & (xin < W - 0.5)
    np.testing.assert_allclose(out[20, ok, 0], xin[ok] - 0.5, atol=1e-3)
    oky = (yin > 0.5) & (yin < H - 0.5)
    np.testing.assert_allclose(out[oky, 20, 1], yin[oky] - 0.5, atol=1e-3)


def test_torch_dataset_targets(tmp_path, open_model):
    make_dataset(tmp_path, open_model, n=2, size=(200, 160))
    assets = assets_from_model(open_model)
    ds = DAD3DHeadsDataset(tmp_path, "train", assets, image_size=128, train=True, seed=3)
    s = ds[0]
    assert s["image"].shape == (3, 128, 128) and "heatmaps" not in s  # made per batch
    assert s["vertices_crop"].shape == (open_model.num_vertices, 2)
    # the targets are the reference projection mapped by the stored crop transform
    from dad3dheads.data.torch_dataset import crop_transform_from_tensor

    T = crop_transform_from_tensor(s["crop"])
    ann = next(iter(iter_samples(tmp_path, "train")))[1]
    lmk = assets.landmarks68(torch.from_numpy(ann.vertices)[None])[0]
    px, _ = project_to_image(
        lmk, torch.from_numpy(ann.model_view), torch.from_numpy(ann.projection), 160.0
    )
    torch.testing.assert_close(T.invert(s["landmarks_crop"].double()), px, atol=1e-4, rtol=0)
    vis = s["landmarks_visible"]
    assert vis.any() and torch.equal(vis, in_crop(s["landmarks_crop"], 128))
    torch.testing.assert_close(s["rotation"], torch.diag(torch.tensor([1.0, -1.0, -1.0])))
    # the random extension is reproducible for a seed and epoch, and another each epoch
    again = DAD3DHeadsDataset(tmp_path, "train", assets, image_size=128, train=True, seed=3)
    torch.testing.assert_close(again[0]["crop"], s["crop"])
    again.set_epoch(1)
    assert not torch.equal(again[0]["crop"], s["crop"])
    ds.set_epoch(1)
    torch.testing.assert_close(ds[0]["crop"], again[0]["crop"])
    ds.set_epoch(0)
    torch.testing.assert_close(ds[0]["crop"], s["crop"])
    ev = DAD3DHeadsDataset(tmp_path, "train", assets, image_size=128, train=False)[0]
    assert not torch.equal(ev["crop"], s["crop"])


def _crop_image_full(image, transform, size):
    """crop_image without cutting the image first (the reference it must equal)."""
    img = torch.from_numpy(np.array(image, dtype=np.float32)).permute(2, 0, 1)[None] / 255.0
    scale, origin = transform.scale, np.array(transform.origin, np.float64)
    factor = int(np.floor(1.0 / scale)) if scale < 0.5 else 1
    if factor > 1:
        H, W = img.shape[-2:]
        img = torch.nn.functional.avg_pool2d(
            img[..., : H - H % factor, : W - W % factor], factor, factor
        )
        scale, origin = scale * factor, origin / factor
    H, W = img.shape[-2:]
    c = torch.arange(size, dtype=torch.float64) + 0.5
    gx = (2.0 * ((c - transform.pad[0]) / scale + origin[0]) / W - 1.0).float()
    gy = (2.0 * ((c - transform.pad[1]) / scale + origin[1]) / H - 1.0).float()
    grid = torch.stack(torch.meshgrid(gy, gx, indexing="ij")[::-1], dim=-1)[None]
    out = torch.nn.functional.grid_sample(img, grid, align_corners=False)
    return out[0].permute(1, 2, 0).numpy()


def test_crop_image_reads_only_the_box_and_equals_the_full_image_warp():
    from dad3dheads.geometry.crop import extend_bbox, head_crop_transform

    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (301, 457, 3), dtype=np.uint8)
    for _ in range(40):
        w, h = rng.uniform(5, 420), rng.uniform(5, 300)
        x, y = rng.uniform(-0.3 * w, 457 - 0.7 * w), rng.uniform(-0.3 * h, 301 - 0.7 * h)
        box = extend_bbox((x, y, w, h), (0.1,) * 4, (457, 301))
        size = int(rng.choice([32, 64, 128]))
        T = head_crop_transform(box, size)
        np.testing.assert_allclose(
            crop_image(img, T, size), _crop_image_full(img, T, size), atol=1e-4
        )
