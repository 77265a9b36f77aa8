"""NoW and Stirling/ESRC end to end on fabricated copies: the ground-truth mesh scores 0 mm,
a mesh with a known error scores it, missing predictions are counted."""

from __future__ import annotations

import numpy as np
import pytest

from dad3dheads.errors import InputError
from dad3dheads.evaluations import (
    NowLayout,
    read_image_list,
    read_views,
    score_now,
    score_stirling,
    write_evaluation_report,
)
from tests.evaluations.fabricate import write_now, write_prediction, write_stirling

NOW_TABLE = "NoW (median / mean / std of the scan-to-mesh distance, mm)"


def _now_predictions(pred, head, lines, skip=(), without_landmarks=(), vertices=None):
    for line in lines:
        subj, ch, name = line.split("/")
        stem = name[:-4]
        if line in skip:
            continue
        write_prediction(
            pred / subj / ch,
            stem,
            head,
            vertices=vertices,
            landmarks=line not in without_landmarks,
            fmt=".ply" if ch == "selfie" else ".obj",
        )


def test_now_ground_truth_scores_zero(tmp_path, head):
    base, lines = write_now(tmp_path / "now", head)
    assert NowLayout.find(tmp_path / "now").root == base
    assert read_image_list(base / "imagepathsvalidation.txt")[0].id.endswith(
        "multiview_neutral/IMG_0001"
    )
    pred = tmp_path / "pred"
    _now_predictions(pred, head, lines, skip={lines[1]})
    res = score_now(tmp_path / "now", pred)
    row = res.tables[NOW_TABLE]["all"]
    assert row["median_mm"] < 1e-6 and row["mean_mm"] < 1e-6 and row["images"] == 3
    assert res.missing == [lines[1][:-4]] and res.counts["scored"] == 3
    per = res.tables["per condition"]
    assert per["expression"]["images"] == 0 and per["selfie"]["images"] == 1
    assert res.tables["per view"]["multiview"]["images"] == 2
    paths = write_evaluation_report(res, tmp_path / "out")
    assert {p.name for p in paths} == {
        "results.json",
        "per_sample.csv",
        "tables.md",
        "cumulative_error.png",
    }
    assert "missing" in (tmp_path / "out" / "per_sample.csv").read_text()


def test_now_known_error_and_landmarks_from_the_embedding(tmp_path, head):
    from dad3dheads.evaluations import SurfaceDistance, face_crop
    from tests.evaluations.fabricate import NOW_SCAN_POSE, to_scan

    _, lines = write_now(tmp_path / "now", head)
    images = read_image_list(
        tmp_path / "now/NoW_Dataset/final_release_version/imagepathsvalidation.txt"
    )
    pred = tmp_path / "pred"
    # the chin pushed 3 mm out (0.003 m in model units), away from the 7 landmarks: with the
    # true landmarks and no refinement the alignment is the scan's pose exactly, so the score
    # is the distance of the cropped scan vertices to the bumped mesh, computed here directly
    chin = head.vertices[:, 1] < head.landmarks[5, 1] - 0.01
    bumped = head.vertices.copy()
    bumped[chin, 2] += 0.003
    _now_predictions(pred, head, lines[:1], vertices=bumped)
    res = score_now(tmp_path / "now", pred, images=images[:1], refine="none")
    R, t = NOW_SCAN_POSE
    scan = to_scan(head.vertices, R, t)
    ids = face_crop(to_scan(head.landmarks, R, t), 1.4).select(scan)
    want = SurfaceDistance(to_scan(bumped, R, t), head.faces).distances(scan[ids])
    # (to the rounding of the files: 1e-9 m vertices, 1e-6 mm landmarks)
    assert res.per_sample[0]["mean_mm"] == pytest.approx(want.mean(), abs=1e-5)
    assert res.per_sample[0]["median_mm"] == pytest.approx(np.median(want), abs=1e-5)
    assert 2.0 < want.max() <= 3.0 + 1e-9 and want.mean() > 0.05  # the bump is measured
    # without a landmark file: refused unless the head model's embedding is given
    (pred / lines[0].rsplit(".", 1)[0]).with_suffix(".npy").unlink()
    _now_predictions(pred, head, lines[:1], without_landmarks={lines[0]})
    res = score_now(tmp_path / "now", pred, images=images[:1])
    assert (
        res.counts["failed"] == 1 and "give --head-model or --assets" in res.excluded[0]["reason"]
    )
    res = score_now(
        tmp_path / "now", pred, images=images[:1], embedding=(head.face_index, head.barycentric)
    )
    assert res.counts["scored"] == 1 and res.per_sample[0]["mean_mm"] < 1e-6


def test_stirling_ground_truth_and_views(tmp_path, head):
    ids = write_stirling(tmp_path / "st", head)
    pred = tmp_path / "pred"
    for i in ids[:2]:
        q, stem = i.split("/")
        write_prediction(pred / q, stem, head)
    res = score_stirling(tmp_path / "st", pred)
    t = res.tables["3D-RMSE (mm), mean / std over images"]
    # the landmark alignment alone: exact to the rounding of the files
    assert t["all all"]["mean_mm"] < 1e-5 and t["all all"]["images"] == 2
    assert t["HQ frontal"]["images"] == 1 and t["LQ side"]["images"] == 1
    assert res.missing == [ids[2]]
    # a views file places an image the names do not
    (tmp_path / "views.txt").write_text("F1001_09.jpg frontal\n")
    q, stem = ids[2].split("/")
    write_prediction(pred / q, stem, head)
    res = score_stirling(
        tmp_path / "st", pred, views=read_views(tmp_path / "views.txt"), refine="none"
    )
    assert res.tables["3D-RMSE (mm), mean / std over images"]["LQ frontal"]["images"] == 1


STIRLING_POOLED = "distances pooled over a row's images (mm): median / mean / std"


def test_stirling_defaults_to_the_released_protocol_and_pools_the_distances(tmp_path, head):
    """The released script's protocol by default (the 7-landmark alignment only, factor
    1.2): a bumped chin is measured as the distances to the bumped mesh, computed here
    directly; a row's median / mean / std pool its images' distances, and the per-image
    3D-RMSE is each image's own."""
    from dad3dheads.evaluations import SurfaceDistance, face_crop
    from tests.evaluations.fabricate import STIRLING_SCAN_POSE, to_scan

    ids = write_stirling(tmp_path / "st", head)
    chin = head.vertices[:, 1] < head.landmarks[5, 1] - 0.01
    bumped = head.vertices.copy()
    bumped[chin, 2] += 0.003
    pred = tmp_path / "pred"
    for i, v in zip(ids[:2], (bumped, head.vertices), strict=True):
        q, stem = i.split("/")
        write_prediction(pred / q, stem, head, vertices=v)
    R, t = STIRLING_SCAN_POSE
    scan = to_scan(head.vertices, R, t)
    crop = face_crop(to_scan(head.landmarks, R, t), 1.2).select(scan)
    want = SurfaceDistance(to_scan(bumped, R, t), head.faces).distances(scan[crop])
    assert 2.0 < want.max() <= 3.0 + 1e-9 and want.mean() > 0.05  # the bump is measured
    res = score_stirling(tmp_path / "st", pred)
    assert res.settings["refine"] == "none" and res.settings["crop_factor"] == 1.2
    hq, lq = res.per_sample  # HQ: the bumped mesh, LQ: the ground truth
    assert hq["rmse_mm"] == pytest.approx(np.sqrt((want**2).mean()), abs=1e-5)
    assert lq["rmse_mm"] < 1e-5 and hq["refine_steps"] == lq["refine_steps"] == 0
    pooled = res.tables[STIRLING_POOLED]
    both = np.concatenate([want, np.zeros_like(want)])
    row = pooled["all all"]
    assert row["images"] == 2 and row["vertices"] == both.size
    assert row["median_mm"] == pytest.approx(np.median(both), abs=1e-5)
    assert row["mean_mm"] == pytest.approx(both.mean(), abs=1e-5)
    assert row["std_mm"] == pytest.approx(both.std(), abs=1e-5)
    assert pooled["HQ all"]["median_mm"] == pytest.approx(np.median(want), abs=1e-5)
    assert pooled["HQ frontal"]["images"] == 1 and "HQ side" not in pooled
    per_image = res.tables["3D-RMSE (mm), mean / std over images"]["all all"]
    assert per_image["mean_mm"] == pytest.approx(hq["rmse_mm"] / 2, abs=1e-6)
    assert set(res.curves) == {"all all", "HQ all", "LQ all"}
    # the paper's rigid ICP, opt-in, moves the mesh toward the bumped scan region
    rigid = score_stirling(tmp_path / "st", pred, refine="rigid")
    assert rigid.per_sample[0]["refine_steps"] > 0
    assert rigid.per_sample[0]["rmse_mm"] < hq["rmse_mm"]


def test_stirling_subject_without_scan_is_listed(tmp_path, head):
    write_stirling(tmp_path / "st", head)
    from tests.evaluations.fabricate import write_image

    write_image(tmp_path / "st" / "Subset_2D_FG2018" / "HQ" / "M2000_01.jpg")
    res = score_stirling(tmp_path / "st", tmp_path)
    assert any(e["id"] == "HQ/M2000_01" and "M2000" in e["reason"] for e in res.excluded)
    with pytest.raises(InputError, match=r"views\.txt:1: expected '<image name> frontal\|side'"):
        (tmp_path / "views.txt").write_text("a.jpg up\n")
        read_views(tmp_path / "views.txt")


def test_now_a_string_landmark_array_fails_its_sample_only(tmp_path, head):
    """Issue 36, S10: one string-typed 7-landmark .npy aborted the whole NoW run."""
    _, lines = write_now(tmp_path / "now", head)
    images = read_image_list(
        tmp_path / "now/NoW_Dataset/final_release_version/imagepathsvalidation.txt"
    )
    pred = tmp_path / "pred"
    _now_predictions(pred, head, lines[:2])
    bad = (pred / lines[0].rsplit(".", 1)[0]).with_suffix(".npy")
    np.save(bad, np.array([["a", "b", "c"]] * 7))
    res = score_now(tmp_path / "now", pred, images=images[:2], refine="none")
    assert res.counts["failed"] == 1 and res.counts["scored"] == 1
    assert "array of numbers, got dtype <U1" in res.excluded[0]["reason"]
    assert str(bad) in res.excluded[0]["reason"]


def test_now_refuses_a_mesh_that_is_not_a_surface(tmp_path, head):
    """Issue 36, M21: an adversarial mesh (50k vertices, random triangles) ran for minutes."""
    from dad3dheads.errors import InputError
    from dad3dheads.evaluations.now import check_surface_mesh

    rng = np.random.default_rng(0)
    v = rng.uniform(-0.1, 0.1, (50_000, 3))
    f = rng.integers(0, len(v), (100_000, 3))
    with pytest.raises(InputError, match="not a surface mesh"):
        check_surface_mesh(v, f, tmp_path / "m.obj")
    check_surface_mesh(head.vertices, head.faces, tmp_path / "ok.obj")  # a head passes
    with pytest.raises(InputError, match="more than the 500,000"):
        check_surface_mesh(np.zeros((500_001, 3)), f, tmp_path / "big.obj")
