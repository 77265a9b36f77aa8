import json
import math

import numpy as np
import pytest
import torch

from dad3dheads.benchmark import (
    SubmissionError,
    Topology,
    load_ground_truth,
    load_submission,
    save_submission_npz,
    score,
)
from dad3dheads.benchmark.io import GroundTruth
from dad3dheads.benchmark.metrics import project_points, zn_accuracy
from dad3dheads.geometry import axis_angle_to_matrix
from dad3dheads.headmodel import HeadModelLayer, load_head_model


def make_gt(n=6, seed=0):
    model = load_head_model("open")
    layer = HeadModelLayer(model, dtype=torch.float64)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        v = (
            layer(
                shape=torch.tensor(rng.normal(0, 1, (1, 20))),
                expression=torch.tensor(rng.normal(0, 0.3, (1, 52))),
            )
            .vertices[0]
            .numpy()
        )
        R = axis_angle_to_matrix(torch.tensor(rng.normal(0, 0.4, 3))).numpy()
        mv = np.eye(4)
        mv[:3, :3], mv[:3, 3] = R, [rng.normal(0, 0.05), rng.normal(0, 0.05), -0.8]
        H = 480.0
        P = np.array(
            [[800, 0, -320, 0], [0, 800, -(H - 240), 0], [0, 0, -1.002, -0.02], [0, 0, -1, 0]]
        )
        attrs = {
            "pose": ["front", "sided", "atypical"][i % 3],
            "expression": bool(i % 2),
            "occlusions": i == 0,
            "quality": "hq",
        }
        out.append(GroundTruth(f"id{i}", np.array([200.0, 100, 240, 260]), v, mv, P, H, attrs))
    return out


def perfect(gt, topo):
    h = np.concatenate([gt.vertices, np.ones((len(gt.vertices), 1))], 1)
    mv_space = (h @ gt.model_view.T)[:, :3]
    pred_v = -mv_space  # z away from the camera: a reflection of MV space
    return {
        "68_landmarks_2d": project_points(
            topo.landmarks68(gt.vertices), gt.model_view, gt.projection, gt.image_height
        ).tolist(),
        "N_landmarks_3d": pred_v.tolist(),
        "7_landmarks_3d": topo.keypoints7(pred_v).tolist(),
        "rotation_matrix": (np.diag([1.0, -1, -1]) @ gt.model_view[:3, :3]).tolist(),
    }


def test_identity_prediction_scores_perfectly(topo):
    gt = make_gt()
    sub = {g.id: perfect(g, topo) for g in gt}
    res = score(gt, sub, topo)
    o = res.overall
    assert o["nme_reprojection"] < 1e-9 and o["z5_accuracy"] == 1.0
    assert o["chamfer"] < 1e-12 and o["pose_error"] < 1e-7 and o["pose_angle_deg"] < 1e-5
    assert res.missing == [] and res.counts["scored"] == 6
    assert res.subsets["pose"]["samples"] == 2 and res.subsets["occlusions"]["samples"] == 1
    assert set(res.attributes["expression"]) == {"true", "false"}


def test_known_rotation_nme_and_missing(topo):
    gt = make_gt(3)
    sub = {g.id: perfect(g, topo) for g in gt}
    R10 = axis_angle_to_matrix(
        torch.tensor([0.0, 0.0, math.radians(10)], dtype=torch.float64)
    ).numpy()
    sub["id0"]["rotation_matrix"] = (R10 @ np.array(sub["id0"]["rotation_matrix"])).tolist()
    sub["id1"]["68_landmarks_2d"] = (
        np.array(sub["id1"]["68_landmarks_2d"]) + np.array([3.0, 4.0])
    ).tolist()
    del sub["id2"]
    res = score(gt, sub, topo)
    rows = {r["id"]: r for r in res.per_sample}
    assert rows["id0"]["pose_error"] == pytest.approx(
        2 * math.sqrt(2) * math.sin(math.radians(5)), abs=1e-9
    )
    assert rows["id0"]["pose_angle_deg"] == pytest.approx(10.0, abs=1e-7)
    assert rows["id1"]["nme_reprojection"] == pytest.approx(5.0 / math.sqrt(240 * 260) * 100)
    assert res.missing == ["id2"] and res.counts["scored"] == 2
    with pytest.raises(SubmissionError, match="no prediction for id2"):
        score(gt, sub, topo, strict=True)


def test_malformed_entries_are_named(topo):
    gt = make_gt(3)
    sub = {g.id: perfect(g, topo) for g in gt}
    sub["id0"]["rotation_matrix"] = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]
    sub["id1"]["68_landmarks_2d"] = sub["id1"]["68_landmarks_2d"][:60]
    sub["id2"]["N_landmarks_3d"][3][1] = float("nan")
    res = score(gt, sub, topo)
    errors = {m["id"]: m["error"] for m in res.malformed}
    assert "[id0] rotation_matrix: not a rotation" in errors["id0"]
    assert "[id1] 68_landmarks_2d: expected shape 68x2" in errors["id1"]
    assert "[id2] N_landmarks_3d: contains NaN" in errors["id2"]


def test_zn_not_applicable_for_other_topologies(topo):
    gt = make_gt(2)
    sub = {g.id: perfect(g, topo) for g in gt}
    sub["id0"]["N_landmarks_3d"] = sub["id0"]["N_landmarks_3d"][:1000]
    res = score(gt, sub, topo)
    rows = {r["id"]: r for r in res.per_sample}
    assert rows["id0"]["z5_accuracy"] is None and rows["id0"]["chamfer"] is not None
    assert res.counts["z5_accuracy"] == 1 and res.counts["chamfer"] == 2


# ---- naive references (the published algorithms, written as plain loops) ----
def ref_zn_official(gt, pred, k):
    d = torch.cdist(torch.tensor(gt, dtype=torch.float32), torch.tensor(gt, dtype=torch.float32))
    order = torch.argsort(d, dim=0)
    cmp = order[:, 1 : k + 1]
    total = 0.0
    for i in range(len(gt)):
        for j in range(k):
            p = int(cmp[i, j])
            total += float((gt[i, 2] >= gt[p, 2]) == (pred[i, 2] >= pred[p, 2]))
    return total / (len(gt) * k)


def ref_zn_knn(gt, pred, k):
    total = 0.0
    for i in range(len(gt)):
        d = np.linalg.norm(gt - gt[i], axis=1)
        d[i] = np.inf
        for p in np.argsort(d, kind="stable")[:k]:
            total += float((gt[i, 2] >= gt[p, 2]) == (pred[i, 2] >= pred[p, 2]))
    return total / (len(gt) * k)


def test_zn_against_naive_loops():
    rng = np.random.default_rng(4)
    gt = rng.normal(size=(400, 3))
    pred = gt + rng.normal(0, 0.3, gt.shape)
    for k in (1, 5, 10):
        ours = zn_accuracy(gt.astype(np.float32), pred, (k,), "official")[k]
        assert ours == pytest.approx(ref_zn_official(gt.astype(np.float32), pred, k), abs=1e-12)
        assert zn_accuracy(gt, pred, (k,), "knn")[k] == pytest.approx(
            ref_zn_knn(gt, pred, k), abs=1e-12
        )


def ref_procrustes(X, Y):
    muX, muY = X.mean(0), Y.mean(0)
    X0, Y0 = X - muX, Y - muY
    nX, nY = np.sqrt((X0**2).sum()), np.sqrt((Y0**2).sum())
    U, s, Vt = np.linalg.svd((X0 / nX).T @ (Y0 / nY), full_matrices=False)
    T = Vt.T @ U.T
    b = s.sum() * nX / nY
    return b, T, muX - b * muY @ T


def test_chamfer_against_naive_loop(topo):
    gt = make_gt(2, seed=3)
    rng = np.random.default_rng(1)
    for g in gt:
        entry = perfect(g, topo)
        v = np.array(entry["N_landmarks_3d"]) * 1.3 + rng.normal(0, 0.004, (topo.num_vertices, 3))
        entry["N_landmarks_3d"] = v.tolist()
        entry["7_landmarks_3d"] = topo.keypoints7(v).tolist()
        res = score([g], {g.id: entry}, topo)
        h = np.concatenate([g.vertices, np.ones((len(g.vertices), 1))], 1)
        mv = (h @ g.model_view.T)[:, :3]
        kp = topo.keypoints7(mv)
        scale = 20.0 / np.linalg.norm(kp[1] - kp[2])
        b, T, c = ref_procrustes(kp * scale, np.array(entry["7_landmarks_3d"]))
        aligned = np.array([b * (x @ T) + c for x in v])
        total = 0.0
        for q in (mv * scale)[topo.face_indices]:
            total += ((aligned - q) ** 2).sum(1).min()
        want = total / len(topo.face_indices)
        assert res.overall["chamfer"] == pytest.approx(want, rel=1e-9)
        assert want > 0.01


def test_npz_submission_and_gt_round_trip(tmp_path, topo):
    gt = make_gt(3)
    sub = {g.id: perfect(g, topo) for g in gt}
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    save_submission_npz(load_submission(tmp_path / "sub.json"), tmp_path / "sub.npz")
    a = score(gt, load_submission(tmp_path / "sub.json"), topo)
    b = score(gt, load_submission(tmp_path / "sub.npz"), topo)
    for k in a.overall:
        assert b.overall[k] == pytest.approx(a.overall[k], abs=1e-4)
    entries = [g.to_json() for g in gt]
    (tmp_path / "gt.json").write_text(json.dumps(entries))
    back = load_ground_truth(tmp_path / "gt.json")
    assert [g.id for g in back] == ["id0", "id1", "id2"] and back[0].attributes == gt[0].attributes
    (tmp_path / "bad.json").write_text(json.dumps(sub)[:100])
    with pytest.raises(SubmissionError, match=r"bad\.json: invalid or truncated JSON"):
        load_submission(tmp_path / "bad.json")


def published_port(gt_list, sub, topo):
    """The released DADEvaluator's arithmetic (float32, loops, aggregation), for equivalence."""
    from collections import defaultdict

    metrics = {
        k: {"overall": [], "attributes": defaultdict(lambda: defaultdict(list))}
        for k in ("nme", "z5", "chamfer", "pose_error")
    }
    for g in gt_list:
        if g.id not in sub:
            continue
        p = sub[g.id]
        v32 = g.vertices.astype(np.float32)
        mv32, P32 = g.model_view.astype(np.float32), g.projection.astype(np.float32)
        homo = np.concatenate([v32, np.ones_like(v32[:, :1])], -1)
        world = (mv32 @ homo.T).T
        l = np.einsum("lk,lkc->lc", topo.lmk_weights.astype(np.float32), v32[topo.lmk_vertices])
        l = np.concatenate([l, np.ones_like(l[:, :1])], -1)
        l = (P32 @ (mv32 @ l.T)).T
        l = l[:, :2] / l[:, 3:]
        l = np.stack([l[:, 0], g.image_height - l[:, 1]], -1)
        pl = np.array(p["68_landmarks_2d"], np.float32)
        nme_v = float(np.mean(np.linalg.norm(l - pl, 2, -1) / np.sqrt(g.bbox[2] * g.bbox[3]))) * 100
        R_gt = (np.diag([1, -1, -1, 1]) @ mv32)[:3, :3]
        pose = np.linalg.norm(
            np.eye(3) - np.array(p["rotation_matrix"], np.float32) @ R_gt.T, "fro"
        )
        gt_head = world[topo.head_indices, :3] * -1
        pred = np.array(p["N_landmarks_3d"], np.float32)
        z5 = ref_zn_official(gt_head, pred[topo.head_indices], 5)
        gw = world[:, :3]
        kp = np.einsum("lk,lkc->lc", topo.lmk_weights, gw[topo.lmk_vertices])[
            [36, 39, 42, 45, 33, 48, 54]
        ]
        scale = 20 / np.linalg.norm(kp[1] - kp[2])
        gw = gw * scale
        b, T, c = ref_procrustes(kp * scale, np.array(p["7_landmarks_3d"], np.float32))
        aligned = torch.tensor(b * (pred @ T) + c, dtype=torch.float32)
        face = torch.tensor(gw[topo.face_indices], dtype=torch.float32)
        ch = float(torch.cdist(face, aligned).min(1).values.square().mean())
        vals = {"nme": nme_v, "z5": z5, "chamfer": ch, "pose_error": float(pose)}
        for k, val in vals.items():
            metrics[k]["overall"].append(val)
            for a, av in (g.attributes or {}).items():
                metrics[k]["attributes"][a][av].append(val)
    overall = {k: np.mean(m["overall"]) for k, m in metrics.items()}
    attrs = {
        k: {a: {av: np.mean(x) for av, x in d.items()} for a, d in m["attributes"].items()}
        for k, m in metrics.items()
    }
    return overall, attrs


def test_official_zn_partners_equal_the_full_distance_matrix(topo):
    # the release sorts columns of cdist(all, all); a narrower cdist rounds
    # differently and reorders near-equidistant mesh points on some CPUs
    from dad3dheads.benchmark.metrics import _zn_partners_official

    for g in make_gt(4, seed=9):
        h = np.concatenate([g.vertices, np.ones((len(g.vertices), 1))], 1)
        head = -(h @ g.model_view.T)[topo.head_indices, :3]
        full = torch.cdist(*(2 * [torch.tensor(head, dtype=torch.float32)]))
        expected = torch.argsort(full[:, 1:11], dim=0).numpy()
        ours = _zn_partners_official(head, 10)
        assert (ours == expected).all(), f"{g.id}: {(ours != expected).sum()} partners differ"


def test_equivalence_with_a_port_of_the_published_evaluator(topo):
    gt = make_gt(8, seed=9)
    rng = np.random.default_rng(2)
    sub = {}
    for g in gt:
        e = perfect(g, topo)
        v = np.array(e["N_landmarks_3d"]) + rng.normal(0, 0.006, (topo.num_vertices, 3))
        e["N_landmarks_3d"] = v.tolist()
        e["7_landmarks_3d"] = (topo.keypoints7(v) + rng.normal(0, 0.002, (7, 3))).tolist()
        e["68_landmarks_2d"] = (np.array(e["68_landmarks_2d"]) + rng.normal(0, 2, (68, 2))).tolist()
        R = axis_angle_to_matrix(torch.tensor(rng.normal(0, 0.1, 3))).numpy()
        e["rotation_matrix"] = (R @ np.array(e["rotation_matrix"])).tolist()
        sub[g.id] = e
    del sub["id3"]  # the published script skips it silently; we list it
    ours = score(gt, sub, topo)
    ref_overall, ref_attrs = published_port(gt, sub, topo)
    names = {
        "nme": "nme_reprojection",
        "z5": "z5_accuracy",
        "chamfer": "chamfer",
        "pose_error": "pose_error",
    }
    assert ours.missing == ["id3"]
    for k, name in names.items():
        assert ours.overall[name] == pytest.approx(ref_overall[k], rel=1e-4)
        for a, d in ref_attrs[k].items():
            for av, val in d.items():
                key = "true" if av is True else "false" if av is False else str(av)
                assert ours.attributes[a][key][name] == pytest.approx(val, rel=1e-4), (k, a, av)


def test_score_cli_writes_reports(tmp_path, topo, capsys):
    from dad3dheads.cli.main import main

    gt = make_gt(4)
    entries = [g.to_json() for g in gt]
    (tmp_path / "gt.json").write_text(json.dumps(entries))
    sub = {g.id: perfect(g, topo) for g in gt[1:]}
    (tmp_path / "sub.json").write_text(json.dumps(sub))
    rc = main(
        [
            "benchmark",
            "score",
            "--gt",
            str(tmp_path / "gt.json"),
            "--submission",
            str(tmp_path / "sub.json"),
            "--head-model",
            "open",
            "--out",
            str(tmp_path / "r"),
            "--zn-mode",
            "both",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "3 / 4 samples" in out and "missing: id0" in out
    res = json.loads((tmp_path / "r" / "results.json").read_text())
    assert set(res) >= {"overall", "subsets", "attributes", "counts", "missing"}
    assert res["missing"] == ["id0"] and res["overall"]["z5_accuracy_knn"] == 1.0
    assert set(res["zn_curve"]) == {"1", "2", "5", "10", "20", "50"}
    for f in ("per_sample.csv", "tables.md", "zn_curve.png", "attribute_pose.png"):
        assert (tmp_path / "r" / f).stat().st_size > 0
    assert "| NME |" in (tmp_path / "r" / "tables.md").read_text()
    assert (
        main(
            [
                "benchmark",
                "score",
                "--gt",
                str(tmp_path / "gt.json"),
                "--submission",
                str(tmp_path / "sub.json"),
                "--head-model",
                "open",
                "--strict",
            ]
        )
        == 1
    )


def test_parallel_scoring_gives_the_same_result(topo):
    gt = make_gt(5, seed=5)
    sub = {g.id: perfect(g, topo) for g in gt[1:]}
    a, b = score(gt, sub, topo), score(gt, sub, topo, workers=2)
    assert (
        a.overall == b.overall
        and a.attributes == b.attributes
        and a.missing == b.missing == ["id0"]
    )


@pytest.mark.assets
def test_flame_topology_from_the_authors_files(assets_dir, flame_pickle):
    from dad3dheads.headmodel import HeadAssets, load_flame_pickle

    topo_f = Topology.from_assets(HeadAssets.from_directory(assets_dir), "flame")
    assert len(topo_f.head_indices) == 3669 and len(topo_f.face_indices) == 2094
    layer = HeadModelLayer(load_flame_pickle(flame_pickle[0]), dtype=torch.float64)
    v = layer(shape=torch.randn(1, 300, dtype=torch.float64)).vertices[0].numpy()
    mv = np.eye(4)
    mv[2, 3] = -1.0
    P = np.array([[900, 0, -320, 0], [0, 900, -240, 0], [0, 0, -1.002, -0.02], [0, 0, -1, 0]])
    g = GroundTruth("f0", np.array([100.0, 100, 200, 200]), v, mv, P, 480.0, None)
    res = score([g], {"f0": perfect(g, topo_f)}, topo_f)
    assert res.overall["z5_accuracy"] == 1.0 and res.overall["chamfer"] < 1e-12
    assert res.overall["nme_reprojection"] < 1e-9
