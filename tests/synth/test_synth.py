import hashlib
import math

import numpy as np
import pytest
import torch

from dad3dheads.data import check_dataset, iter_samples, read_split
from dad3dheads.geometry import matrix_to_euler, model_view_to_vision_rotation, project_to_image
from dad3dheads.render import OrthographicCamera, PerspectiveCamera, render_mesh
from dad3dheads.synth import SynthConfig, compose, make_bundle, pose_category, sample_scene
from dad3dheads.synth.scene import EXPRESSION_THRESHOLD, OCCLUSION_THRESHOLD

CFG = SynthConfig(width=160, height=128, seed=11, antialias=1)
COUNTS = {"train": 6, "val": 2, "test": 2}


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    from dad3dheads.synth import synthesize

    root = tmp_path_factory.mktemp("synth")
    synthesize(root, COUNTS, CFG, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def bundle():
    return make_bundle(CFG)


def _digest(root):
    h = hashlib.sha256()
    for p in sorted((root / "DAD-3DHeadsDataset").rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_generated_dataset_passes_check(synth_root, bundle):
    _, _, assets = bundle
    problems, counts = check_dataset(synth_root, num_vertices=assets.num_vertices)
    assert problems == [] and counts == COUNTS
    recs = read_split(synth_root, "train")
    assert {r.item_id for r in recs} == {f"train_0011_{i:06d}" for i in range(6)}
    assert all(
        set(r.attributes)
        >= {"quality", "gender", "expression", "pose", "occlusions", "standard light", "age"}
        for r in recs
    )


def test_deterministic_whatever_the_workers(synth_root, tmp_path):
    from dad3dheads.synth import synthesize

    synthesize(tmp_path, COUNTS, CFG, workers=2, progress=False)
    assert _digest(tmp_path) == _digest(synth_root)


def test_reference_projection_matches_renderer(synth_root, bundle):
    """Silhouette IoU >= 0.98 and landmark pixels within 0.5 px, for every sample."""
    b, info, assets = bundle
    W, H = CFG.width, CFG.height
    for split, n in COUNTS.items():
        for (rec, ann), idx in zip(iter_samples(synth_root, split), range(n), strict=True):
            scene = sample_scene(CFG.seed, split, idx, model_info=info)
            res = compose(scene, b, W, H, antialias=1)
            np.testing.assert_allclose(res.annotation.vertices, ann.vertices, atol=1e-6)
            v = torch.from_numpy(ann.vertices)
            mv, P = torch.from_numpy(ann.model_view), torch.from_numpy(ann.projection)
            px, w = project_to_image(v, mv, P, float(H))
            ref_pts = np.concatenate([px.numpy(), w.numpy()[:, None]], 1)
            ref = render_mesh(ref_pts, b.faces, OrthographicCamera(1.0, 0.0, 0.0, W, H))
            a, r = res.mask > 0.5, ref.mask > 0.5
            iou = (a & r).sum() / max((a | r).sum(), 1)
            assert iou >= 0.98, (rec.item_id, iou)
            # landmarks: the renderer's camera vs the dataset formula
            f = P[0, 0].item()
            cam = PerspectiveCamera(f, f, -P[0, 2].item(), H + P[1, 2].item(), W, H)
            lmk = assets.landmarks68(v[None])[0]
            ref_l, _ = project_to_image(lmk, mv, P, float(H))
            vis = (mv[:3, :3] @ lmk.T + mv[:3, 3:]).T.numpy() @ np.diag([1.0, -1.0, -1.0])
            cam_l = cam.project(vis)[:, :2]
            assert np.abs(cam_l - ref_l.numpy()).max() < 0.5, rec.item_id


def test_attributes_are_true_by_construction(synth_root, bundle):
    _, info, _ = bundle
    for split, n in COUNTS.items():
        for (rec, ann), idx in zip(iter_samples(synth_root, split), range(n), strict=True):
            R = model_view_to_vision_rotation(torch.from_numpy(ann.model_view))
            yaw, pitch, roll = (math.degrees(a) for a in matrix_to_euler(R, "dad3d"))
            assert rec.attributes["pose"] == pose_category(yaw, pitch, roll)
            scene = sample_scene(CFG.seed, split, idx, model_info=info)
            assert rec.attributes["expression"] == (
                scene.expression_strength >= EXPRESSION_THRESHOLD
            )
            assert rec.attributes["quality"] == ("lq" if scene.degradation else "hq")
            assert rec.attributes["standard light"] == scene.standard_light
            assert rec.attributes["age"] == scene.age and rec.attributes["gender"] == scene.gender


def test_attribute_samplers_cover_the_vocabularies(bundle):
    _, info, _ = bundle
    seen: dict[str, set] = {}
    occl = []
    b = bundle[0]
    for i in range(60):
        s = sample_scene(3, "train", i, model_info=info)
        for k, v in s.attributes.items():
            seen.setdefault(k, set()).add(v)
        if s.occluders and len(occl) < 3:
            occl.append(compose(s, b, 96, 96, antialias=1).occlusion_fraction)
    assert seen["pose"] == {"front", "sided", "atypical"}
    assert seen["quality"] == {"hq", "lq"} and seen["expression"] == {True, False}
    assert seen["standard light"] == {True, False}
    assert seen["age"] == {"child", "young", "middle_aged", "senior"}
    assert any(o >= OCCLUSION_THRESHOLD for o in occl)


def test_synth_refuses_to_overwrite(synth_root):
    from dad3dheads.cli.main import main

    assert main(["synth", "--out", str(synth_root), "--train", "1", "--no-progress"]) == 1


def test_corrupted_copies_of_a_generated_dataset_fail_with_the_file_named(
    synth_root, tmp_path, bundle
):
    import json
    import shutil

    n_vertices = bundle[2].num_vertices
    cases = {
        "truncated": lambda d: (d / "train/annotations/train_0011_000000.json").write_text(
            (d / "train/annotations/train_0011_000000.json").read_text()[:1000]
        ),
        "vertex_count": lambda d: (d / "train/annotations/train_0011_000001.json").write_text(
            json.dumps(
                {
                    **json.loads((d / "train/annotations/train_0011_000001.json").read_text()),
                    "vertices": [[0.0, 0.0, 0.0]] * 10,
                }
            )
        ),
        "missing_image": lambda d: (d / "val/images/val_0011_000001.png").unlink(),
        "nan": None,  # below
    }
    expected = {
        "truncated": "train_0011_000000.json: invalid or truncated JSON",
        "vertex_count": "train_0011_000001.json: 10 vertices, the head model has",
        "missing_image": "val_0011_000001.png: image file not found",
        "nan": "train_0011_000002.json: 'vertices' contains non-finite numbers",
    }
    for name, corrupt in cases.items():
        root = tmp_path / name
        shutil.copytree(synth_root, root)
        d = root / "DAD-3DHeadsDataset"
        if name == "nan":
            p = d / "train/annotations/train_0011_000002.json"
            raw = json.loads(p.read_text())
            raw["vertices"][5][1] = float("nan")
            p.write_text(json.dumps(raw))
        else:
            corrupt(d)
        problems, _ = check_dataset(root, num_vertices=n_vertices)
        text = "\n".join(map(str, problems))
        assert len(problems) == 1 and expected[name] in text, (name, text)


@pytest.mark.assets
def test_synth_with_a_flame_format_model(tmp_path, flame_pickle, assets_dir):
    from dad3dheads.synth import synthesize

    cfg = SynthConfig(
        head_model=f"flame:{flame_pickle[0]}",
        assets_dir=str(assets_dir),
        width=96,
        height=96,
        seed=1,
        antialias=1,
    )
    synthesize(tmp_path, {"train": 2}, cfg, progress=False)
    problems, counts = check_dataset(tmp_path, num_vertices=5023)
    assert problems == [] and counts == {"train": 2}
    rec = read_split(tmp_path, "train")[0]
    assert rec.attributes["gender"] == "undefined" and "age" not in rec.attributes


def test_make_gt_from_a_dataset(synth_root, tmp_path):
    import json

    from dad3dheads.cli.main import main

    out = tmp_path / "gt.json"
    assert (
        main(
            [
                "benchmark",
                "make-gt",
                "--dataset",
                str(synth_root),
                "--split",
                "val",
                "--out",
                str(out),
                "--with-attributes",
            ]
        )
        == 0
    )
    entries = json.loads(out.read_text())
    assert [e["id"] for e in entries] == ["val_0011_000000", "val_0011_000001"]
    assert set(entries[0]) == {
        "id",
        "bbox",
        "vertices",
        "model_view_matrix",
        "projection_matrix",
        "image_height",
        "attributes",
    }
    assert entries[0]["image_height"] == CFG.height
    assert (
        main(
            [
                "benchmark",
                "make-gt",
                "--dataset",
                str(synth_root),
                "--split",
                "val",
                "--out",
                str(tmp_path / "gt.npz"),
            ]
        )
        == 0
    )
