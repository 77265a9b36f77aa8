"""The JSON API (docs/annotate.md) through FastAPI's TestClient: every route, and the
404 / 409 / 422 / 401 / 413 / 403 answers."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from dad3dheads.annotate.server import create_app

from .conftest import ANNOTATOR, H, W, known_head, pins_of


def _angle_deg(A, B) -> float:
    c = (np.trace(np.asarray(A).T @ np.asarray(B)) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_info_topology_and_listing(client, head):
    info = client.get("/api/info").json()
    assert info["head_model"] == "open" and info["num_vertices"] == head.num_vertices
    assert info["num_faces"] == head.num_faces and info["num_images"] == 3
    topo = client.get("/api/topology").json()
    assert len(topo["faces"]) == head.num_faces
    assert len(topo["landmarks_68"]["face"]) == 68 and len(topo["landmarks_68"]["bary"]) == 68
    assert len(topo["keypoints_191"]) == 191
    listing = client.get("/api/images").json()
    assert [i["id"] for i in listing] == [1, 2, 3]
    assert {(i["status"], i["version"], i["width"]) for i in listing} == {("todo", 0, W)}


def test_pins_from_a_known_head_recover_it(client, head):
    truth = known_head(head)
    pins = pins_of(head, truth, count=30)
    r = client.put("/api/images/1/pins", json={"pins": pins, "base_version": 0})
    assert r.status_code == 200, r.text
    a = r.json()
    assert a["version"] == 1 and a["status"] == "in_progress" and a["mode"] == "pins"
    fit = a["fit"]
    assert fit["rms_px"] < 0.5 and len(fit["residuals_px"]) == 30
    assert _angle_deg(fit["rotation_matrix"], truth.rotation) < 2.0
    np.testing.assert_allclose(fit["landmarks_68"], head.fitter.landmarks_68(truth), atol=2.0)
    # the dataset's matrices (docs/conventions.md §2) project the fitted mesh onto the
    # fitted pixels
    fitted = head.head_fit(fit, W, H, "test")
    mesh = head.fitter.mesh(fitted)
    MV, P = np.array(fit["model_view_matrix"]), np.array(fit["projection_matrix"])
    c = np.c_[mesh, np.ones(len(mesh))] @ (P @ MV).T
    px = np.stack([c[:, 0] / c[:, 3], H - c[:, 1] / c[:, 3]], 1)
    np.testing.assert_allclose(px, fitted.project(mesh)[0], atol=1e-6)
    assert client.get("/api/images/1").json()["fit"] == fit
    assert client.get("/api/images").json()[0]["version"] == 1


def test_a_stale_version_is_409_with_the_current_one(client, head):
    pins = pins_of(head, known_head(head), count=8)
    assert client.put("/api/images/2/pins", json={"pins": pins, "base_version": 0}).is_success
    r = client.put("/api/images/2/pins", json={"pins": pins[:4], "base_version": 0})
    assert r.status_code == 409 and r.json()["version"] == 1
    r = client.put("/api/images/2/status", json={"status": "done", "base_version": 5})
    assert r.status_code == 409 and r.json()["version"] == 1
    assert len(client.get("/api/images/2").json()["pins"]) == 8


@pytest.mark.parametrize(
    "pin, message",
    [
        ({"vertex": 10**6, "x": 1, "y": 2}, "'vertex' must be an integer"),
        ({"face": 3, "bary": [0.5, 0.5], "x": 1, "y": 2}, "'bary' must be three"),
        ({"vertex": 1, "x": "a", "y": 2}, "'x' must be a finite number"),
        ({"vertex": 1, "face": 2, "x": 1, "y": 2}, "exactly one of"),
        ({"vertex": 1, "x": 1, "y": 2, "colour": 1}, "unknown key"),
        ("vertex 1", "a pin must be an object"),
    ],
)
def test_a_bad_pin_is_422_with_the_message(client, pin, message):
    r = client.put("/api/images/1/pins", json={"pins": [pin], "base_version": 0})
    assert r.status_code == 422 and message in r.json()["detail"]
    assert client.get("/api/images/1").json()["version"] == 0


def test_unknown_images_are_404(client):
    for method, path in [
        ("get", "/api/images/99"),
        ("get", "/api/images/99/file"),
        ("get", "/api/images/99/mesh"),
        ("get", "/api/images/99/history"),
        ("post", "/api/images/99/suggest"),
    ]:
        assert getattr(client, method)(path).status_code == 404, path
    r = client.put("/api/images/99/pins", json={"pins": [], "base_version": 0})
    assert r.status_code == 404 and "no image 99" in r.json()["detail"]
    assert client.get("/api/images/abc").status_code == 422


def test_points_mode_status_attributes_undo_redo_history(client, head):
    lm = head.fitter.landmarks_68(known_head(head)).tolist()
    lm[5] = None
    r = client.put(
        "/api/images/3/points",
        json={"points": lm, "base_version": 0},
        headers={"X-Annotator": "ann"},
    )
    a = r.json()
    assert r.status_code == 200 and a["mode"] == "points68" and a["points_68"][5] is None
    assert a["fit"]["rms_px"] < 3
    bad = client.put("/api/images/3/points", json={"points": lm[:60], "base_version": 1})
    assert bad.status_code == 422 and "68" in bad.json()["detail"]
    r = client.put("/api/images/3/status", json={"status": "done", "base_version": 1})
    assert r.json()["status"] == "done"
    r = client.put("/api/images/3/status", json={"status": "finished", "base_version": 2})
    assert r.status_code == 422
    attrs = {"gender": "female", "expression": "true", "standard light": False}
    r = client.put("/api/images/3/attributes", json={"attributes": attrs, "base_version": 2})
    assert r.json()["attributes"] == {
        "gender": "female",
        "expression": True,
        "standard light": False,
    }
    r = client.put(
        "/api/images/3/attributes", json={"attributes": {"hair": "x"}, "base_version": 3}
    )
    assert r.status_code == 422 and "unknown attribute 'hair'" in r.json()["detail"]
    r = client.post("/api/images/3/undo", json={"base_version": 3})
    assert r.json()["attributes"] == {} and r.json()["can_redo"]
    r = client.post("/api/images/3/redo", json={"base_version": 4})
    assert r.json()["attributes"]["gender"] == "female" and not r.json()["can_redo"]
    assert client.post("/api/images/3/redo", json={"base_version": 5}).status_code == 409
    hist = client.get("/api/images/3/history").json()
    assert [h["kind"] for h in hist] == ["init", "points", "status", "attributes", "undo", "redo"]
    assert hist[1]["annotator"] == "ann" and hist[2]["annotator"] == ANNOTATOR
    assert "state" not in hist[1]
    assert client.get("/api/images/3/history?states=true").json()[1]["state"]["mode"] == "points68"


def test_tracks_are_separate_and_validated(client, head):
    pins = pins_of(head, known_head(head), count=6)
    r = client.put("/api/images/1/pins?track=alice", json={"pins": pins, "base_version": 0})
    assert r.json()["track"] == "alice" and r.json()["version"] == 1
    assert client.get("/api/images/1").json()["version"] == 0
    assert client.get("/api/images/1?track=alice").json()["version"] == 1
    assert client.get("/api/images/1?track=bad/name").status_code == 422
    assert client.get("/api/info").json()["tracks"] == ["alice"]


def test_client_ids_make_retries_safe(client):
    body = {"status": "done", "base_version": 0, "client_id": "edit-1"}
    first = client.put("/api/images/1/status", json=body).json()
    again = client.put("/api/images/1/status", json=body).json()
    assert first["version"] == again["version"] == 1 and again["replayed"]
    assert len(client.get("/api/images/1/history").json()) == 2


def test_mesh_file_and_front_end(client, head):
    m = client.get("/api/images/1/mesh").json()
    assert m["source"] == "prior" and m["version"] == 0
    v = np.asarray(m["vertices_px"])
    assert v.shape == (head.num_vertices, 3) and (v[:, 2] > 0).all()
    assert np.asarray(m["vertices_camera"]).shape == (head.num_vertices, 3)
    vis = np.asarray(m["visible"])
    assert set(vis.tolist()) == {0, 1} and 0.2 < vis.mean() < 0.8
    # the frontal start pose: the nose tip is seen, the back of the head is not
    cam = np.asarray(m["vertices_camera"])
    assert vis[np.argmin(cam[:, 2])] == 1 and vis[np.argmax(cam[:, 2])] == 0
    pins = pins_of(head, known_head(head), count=8)
    client.put("/api/images/1/pins", json={"pins": pins, "base_version": 0})
    assert client.get("/api/images/1/mesh").json()["source"] == "fit"
    f = client.get("/api/images/1/file")
    assert f.status_code == 200 and f.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(f.content)).size == (W, H)
    assert client.get("/api/images/2/file").headers["content-type"] == "image/jpeg"
    assert client.get("/").status_code == 200 and "html" in client.get("/").text.lower()
    schema = client.get("/openapi.json").json()
    assert {"PinsBody", "PointsBody", "StatusBody", "AttributesBody"} <= set(
        schema["components"]["schemas"]
    )


def _png(size=(64, 48), value=7) -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", size, (value, 2 * value, 3)).save(buf, format="PNG")
    return buf.getvalue()


def test_uploads(client, monkeypatch):
    r = client.post("/api/images", files={"file": ("face.png", _png(), "image/png")})
    assert r.status_code == 201, r.text
    new = r.json()
    assert new["added"] and (new["width"], new["height"]) == (64, 48)
    assert client.get(f"/api/images/{new['id']}/file").content == _png()
    again = client.post("/api/images", files={"file": ("other.png", _png(), "image/png")})
    assert again.status_code == 200 and again.json() == {**new, "added": False}
    raw = client.post(
        "/api/images?name=raw.png",
        content=_png(value=9),
        headers={"content-type": "application/octet-stream"},
    )
    assert raw.status_code == 201 and raw.json()["original_name"] == "raw.png"
    bad = client.post("/api/images", files={"file": ("x.png", b"nope", "image/png")})
    assert bad.status_code == 422 and "x.png" in bad.json()["detail"]
    # the server's folders stay its own (issue 36, M5: the staging copy's path leaked)
    root = str(client.app.state.service.project.root.resolve())
    assert root not in bad.text and ".incoming-" not in bad.text
    assert client.post("/api/images", content=b"").status_code == 422
    from dad3dheads.annotate import server

    monkeypatch.setattr(server, "MAX_IMAGE_BYTES", 10)
    big = client.post("/api/images", content=b"x" * 100_000)
    assert big.status_code == 413
    assert len(client.get("/api/images").json()) == 5


def test_token_is_checked_on_every_api_route(project, head):
    with TestClient(create_app(project, token="s3cret")) as c:
        assert c.get("/api/info").status_code == 401
        assert c.get("/api/info", headers={"X-Dad3d-Token": "wrong"}).status_code == 401
        assert (
            c.put("/api/images/1/status", json={"status": "done", "base_version": 0}).status_code
            == 401
        )
        assert c.get("/api/info", headers={"X-Dad3d-Token": "s3cret"}).status_code == 200
        assert c.get("/api/images/1/file?token=s3cret").status_code == 200
        assert c.get("/").status_code == 200  # the page itself carries no data


def test_cross_site_writes_and_foreign_hosts_are_refused(project, head):
    with TestClient(create_app(project), headers={"X-Annotator": ANNOTATOR}) as c:
        r = c.put(
            "/api/images/1/status",
            json={"status": "done", "base_version": 0},
            headers={"Origin": "http://evil.example"},
        )
        assert r.status_code == 403
        ok = c.put(
            "/api/images/1/status",
            json={"status": "done", "base_version": 0},
            headers={"Origin": "http://testserver"},
        )
        assert ok.status_code == 200
    with TestClient(create_app(project, allowed_hosts=["127.0.0.1"])) as c:
        assert c.get("/api/info").status_code == 400  # Host: testserver
        assert c.get("/api/info", headers={"Host": "127.0.0.1"}).status_code == 200


def test_suggest_route_stores_a_new_prior(client, head, monkeypatch):
    from dad3dheads.annotate.suggest import Suggester

    from .test_project import _FakePredictor

    lm = head.fitter.landmarks_68(known_head(head, yaw_deg=-25))
    monkeypatch.setattr(Suggester, "_load", lambda self: _FakePredictor(lm))
    a = client.post("/api/images/2/suggest").json()
    (s,) = a["suggestions"]
    assert len(s["pins"]) == 68 and a["version"] == 0
    m = client.get("/api/images/2/mesh").json()
    assert m["source"] == "prior"
    # the prior turned the head: its landmarks lie on the suggested points
    np.testing.assert_allclose(s["fit"]["landmarks_68"], lm, atol=1.0)


def test_huge_ids_and_overflowing_pins_are_client_errors(client):
    """Issue 36: an image id >= 2**63 was a 500 (M2); pins of 10**400 or 1e300 were a
    plain-text 500 (M1)."""
    for path in ("/api/images/9223372036854775808", "/api/images/99999999999999999999/mesh"):
        r = client.get(path)
        assert r.status_code == 404, (path, r.status_code, r.text)
    big = '{"pins": [{"vertex": 1, "x": 1' + "0" * 400 + ', "y": 5}], "base_version": 0}'
    r = client.put("/api/images/1/pins", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/json")
    assert len(r.text) < 2000  # the reason, not the body echoed back


def test_an_image_whose_copy_was_deleted_is_a_404_that_names_no_server_path(client, caplog):
    """Issue 36, M6: a deleted copy gave a 500."""
    service = client.app.state.service
    row = service.store.image(1)
    path = service.project.image_path(row)
    data = path.read_bytes()
    path.unlink()
    try:
        r = client.get("/api/images/1/file")
        assert r.status_code == 404 and str(path.parent) not in r.text
        assert "missing from the project" in r.json()["detail"]
        assert str(path) in caplog.text  # the server's log names it
    finally:
        path.write_bytes(data)


def test_bodies_are_bounded_and_never_echoed(client):
    """Issue 36, M3: no limit on pin count or body size, and a 422 echoed the whole body."""
    from dad3dheads.annotate.server import MAX_JSON_BODY

    huge = {"pins": [{"vertex": 1, "x": 1.0, "y": 2.0}] * 40_000, "base_version": 0}
    r = client.put("/api/images/1/pins", json=huge)
    assert r.status_code == 413 and len(r.text) < 500
    many = {"pins": [{"vertex": 1, "x": 1.0, "y": 2.0}] * 1500, "base_version": 0}
    assert len(json.dumps(many)) < MAX_JSON_BODY
    r = client.put("/api/images/1/pins", json=many)
    assert r.status_code == 422 and "at most 1000" in r.text
    junk = {"pins": "x" * 200_000, "base_version": 0}
    r = client.put("/api/images/1/pins", json=junk)
    assert r.status_code == 422 and len(r.text) < 5000 and "xxxx" not in r.text


def test_a_full_disk_is_a_json_answer(project, monkeypatch):
    """Issue 36, M4: disk full gave a plain-text 500."""
    import errno

    from dad3dheads.annotate.service import AnnotationService

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", "/srv/secret/annotations.sqlite")

    monkeypatch.setattr(AnnotationService, "put_pins", full)
    with TestClient(create_app(project), raise_server_exceptions=False) as c:
        r = c.put("/api/images/1/pins", json={"pins": [], "base_version": 0})
    assert r.status_code == 507 and "disk is full" in r.json()["detail"]
    assert "/srv/secret" not in r.text


# ---------------------------------------------------------------- issue 38


@pytest.fixture(scope="module")
def real_project(tmp_path_factory):
    """The astronaut and Grace Hopper, pre-annotated by the shipped default model."""
    import matplotlib
    from skimage import data

    from dad3dheads.annotate.project import init_project

    d = tmp_path_factory.mktemp("real")
    Image.fromarray(data.astronaut()).save(d / "astronaut.png")
    hopper = f"{matplotlib.get_data_path()}/sample_data/grace_hopper.jpg"
    report = init_project(d / "proj", [d / "astronaut.png", hopper], suggest=True)
    assert (report.suggested, report.no_face) == (2, 0)
    return d / "proj"


@pytest.mark.parametrize("image", [1, 2])
def test_suggested_pins_on_their_own_pixels_leave_the_pre_annotation(real_project, tmp_path, image):
    """Issue 38, 1: below 6 pins the fit reset shape and expression to the mean face, so
    accepting one suggested pin (the nose tip's) moved the 68 landmarks 4.2 px (astronaut)
    and 10.5 px (Grace Hopper) on average, 8.3 and 19.8 px at most."""
    import shutil

    proj = tmp_path / "p"
    shutil.copytree(real_project, proj)
    with TestClient(create_app(proj), headers={"X-Annotator": ANNOTATOR}) as c:
        a = c.get(f"/api/images/{image}").json()
        (s,) = a["suggestions"]
        prior_lm = np.asarray(s["fit"]["landmarks_68"])
        version = 0
        for n in (1, 2, 5, 6, 12):
            r = c.put(
                f"/api/images/{image}/pins",
                json={"pins": s["pins"][30 : 30 + n], "base_version": version},
            )
            assert r.status_code == 200, r.text
            fit = r.json()["fit"]
            version = r.json()["version"]
            moved = np.linalg.norm(np.asarray(fit["landmarks_68"]) - prior_lm, axis=1)
            assert moved.max() < 0.5, (n, moved.mean(), moved.max())
            # the suggestion's other landmarks anchor the fit (service.ANCHOR_WEIGHT): the
            # whole head is fitted, and stays where the pre-annotation put it
            assert fit["stage"] == "full"
            np.testing.assert_allclose(
                fit["params"]["shape"], s["fit"]["params"]["shape"], atol=1e-3
            )


def test_the_prior_face_is_kept_until_pins_free_it(head):
    """Issue 38, 1, in the fitter: a rigid fit (1 to 5 pins) holds the prior's shape,
    expression and jaw, and a full fit pulls toward them, not toward the mean face."""
    truth = known_head(head)
    truth.jaw = 0.1
    pins = head.pins(pins_of(head, truth, count=4))
    res = head.fitter.fit(W, H, pins=pins, prior=truth)
    np.testing.assert_array_equal(res.fit.shape, truth.shape)
    np.testing.assert_array_equal(res.fit.expression, truth.expression)
    assert res.fit.jaw == truth.jaw and res.rms_px < 1e-6
    many = head.pins(pins_of(head, truth, count=8))
    res = head.fitter.fit(W, H, pins=many, prior=truth)
    np.testing.assert_allclose(res.fit.shape, truth.shape, atol=1e-6)
    assert res.rms_px < 1e-6


def test_editing_a_done_image_reopens_it(client, head):
    """Issue 38, 7: an edit of a done image left it done."""
    pins = pins_of(head, known_head(head), count=8)
    a = client.put("/api/images/1/pins", json={"pins": pins, "base_version": 0}).json()
    a = client.put("/api/images/1/status", json={"status": "done", "base_version": 1}).json()
    assert a["status"] == "done" and "reopened" not in a
    a = client.put("/api/images/1/pins", json={"pins": pins[:7], "base_version": 2}).json()
    assert a["status"] == "in_progress" and a["reopened"] is True
    client.put("/api/images/1/status", json={"status": "done", "base_version": 3})
    body = {"attributes": {"gender": "male"}, "base_version": 4}
    a = client.put("/api/images/1/attributes", json=body).json()
    assert a["status"] == "in_progress" and a["reopened"] is True
    # undo goes back to the state that was current: done again
    assert client.post("/api/images/1/undo", json={"base_version": 5}).json()["status"] == "done"
    # needs_review stays as it is (a reviewer asked for it)
    client.put("/api/images/2/status", json={"status": "needs_review", "base_version": 0})
    a = client.put("/api/images/2/pins", json={"pins": pins, "base_version": 1}).json()
    assert a["status"] == "needs_review" and "reopened" not in a
    listing = {i["id"]: i["status"] for i in client.get("/api/images").json()}
    assert listing[1] == "done" and listing[2] == "needs_review"


@pytest.mark.parametrize("name", [None, "", "   ", "anonymous", "Anonymous"])
def test_an_edit_without_an_annotator_is_refused(project, head, name):
    """Issue 38, 8: the annotator was optional (36 of 48 edits were "anonymous")."""
    headers = {} if name is None else {"X-Annotator": name}
    pins = pins_of(head, known_head(head), count=6)
    with TestClient(create_app(project), headers=headers) as c:
        for method, path, body in [
            ("put", "/api/images/1/pins", {"pins": pins, "base_version": 0}),
            ("put", "/api/images/1/points", {"points": [None] * 68, "base_version": 0}),
            ("put", "/api/images/1/status", {"status": "done", "base_version": 0}),
            ("put", "/api/images/1/attributes", {"attributes": {}, "base_version": 0}),
            ("post", "/api/images/1/undo", {"base_version": 0}),
            ("post", "/api/images/1/redo", {"base_version": 0}),
        ]:
            r = getattr(c, method)(path, json=body)
            assert r.status_code == 422, (path, r.status_code)
            detail = r.json()["detail"]
            assert detail.startswith("X-Annotator: an edit must name its annotator"), detail
        assert c.get("/api/images/1").json()["version"] == 0
        assert c.get("/api/images/1/history").json() == []  # nothing stored


def test_info_names_the_track_and_annotator(client):
    """Issue 38, 8: the page could not show under which track and name it edits."""
    info = client.get("/api/info").json()
    assert info["track"] == "main" and info["annotator"] == ANNOTATOR
    info = client.get("/api/info?track=alice", headers={"X-Annotator": " Alice "}).json()
    assert info["track"] == "alice" and info["annotator"] == "Alice"
    client.put(
        "/api/images/1/status",
        json={"status": "done", "base_version": 0},
        headers={"X-Annotator": " Alice "},
    )
    assert client.get("/api/images/1/history").json()[1]["annotator"] == "Alice"


def test_pins_are_named_by_landmark_or_region(client, head):
    """Issue 38, 12: pins were listed as "f3315 -> x, y"."""
    topo = client.get("/api/topology").json()
    names = topo["landmark_names_68"]
    assert len(names) == 68 and names[30] == "nose tip" and names[8] == "chin"
    assert names[2] == "jaw 3" and names[36] == "right eye outer corner"
    vn = topo["vertex_names"]
    assert len(vn["index"]) == head.num_vertices
    vertex_name = [vn["names"][i] for i in vn["index"]]
    # the subject's right eye is on the image's left in a frontal view
    start = head.fitter.initial(W, H)
    lm = head.fitter.landmarks_68(start)
    assert lm[36, 0] < lm[39, 0] < lm[42, 0] < lm[45, 0]
    left_ball = head.assets.vertex_sets["left_eyeball"]
    assert {vertex_name[v] for v in left_ball} == {"left eyeball"}
    names_by_vertex = head.names.landmark_vertex
    tip = next(v for v, i in names_by_vertex.items() if i == 30)
    region_vertex = int(head.assets.regions_191["nose/nose_left_wing"][0])
    back = int(np.argmin(np.asarray(head.data.v_template)[:, 2]))  # the back of the head
    emb = head.assets.landmarks_68
    pins = [
        {"vertex": tip, "x": 100.0, "y": 100.0},
        {"face": int(emb.face_index[45]), "bary": emb.barycentric[45].tolist(), "x": 5, "y": 5},
        {"vertex": region_vertex, "x": 110.0, "y": 100.0},
        {"vertex": back, "x": 120.0, "y": 100.0},
    ]
    a = client.put("/api/images/1/pins", json={"pins": pins, "base_version": 0}).json()
    assert a["pin_names"][:3] == ["nose tip", "left eye outer corner", "nose left wing"]
    assert a["pin_names"][3].startswith(("head", "skin"))
    assert len(a["pin_names"]) == len(a["pins"]) == 4
    assert client.get("/api/images/1").json()["pin_names"] == a["pin_names"]


def test_suggested_pins_are_named(client, head, monkeypatch):
    from dad3dheads.annotate.suggest import Suggester

    from .test_project import _FakePredictor

    lm = head.fitter.landmarks_68(known_head(head))
    monkeypatch.setattr(Suggester, "_load", lambda self: _FakePredictor(lm))
    (s,) = client.post("/api/images/2/suggest").json()["suggestions"]
    assert s["pin_names"] == client.get("/api/topology").json()["landmark_names_68"]


def test_the_mesh_as_float32_bytes(client, head):
    """Issue 38: the mesh was 250 kB of JSON per edit."""
    pins = pins_of(head, known_head(head), count=8)
    client.put("/api/images/1/pins", json={"pins": pins, "base_version": 0})
    js = client.get("/api/images/1/mesh")
    assert js.headers["content-type"] == "application/json"
    for r in (
        client.get("/api/images/1/mesh?format=binary"),
        client.get("/api/images/1/mesh", headers={"Accept": "application/octet-stream"}),
    ):
        assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
        V = head.num_vertices
        assert int(r.headers["X-Mesh-Vertices"]) == V and len(r.content) == V * 25
        assert r.headers["X-Mesh-Version"] == "1" and r.headers["X-Mesh-Source"] == "fit"
        assert r.headers["X-Mesh-Layout"].startswith("vertices_px <f4[V,3]")
        px = np.frombuffer(r.content, "<f4", V * 3).reshape(V, 3)
        cam = np.frombuffer(r.content, "<f4", V * 3, offset=V * 12).reshape(V, 3)
        vis = np.frombuffer(r.content, np.uint8, V, offset=V * 24)
        m = js.json()
        np.testing.assert_allclose(px, m["vertices_px"], atol=2e-3)
        np.testing.assert_allclose(cam, m["vertices_camera"], atol=1e-6)
        np.testing.assert_array_equal(vis, m["visible"])
        assert len(r.content) < len(js.content) / 2
    assert client.get("/api/images/1/mesh?format=xml").status_code == 422
    assert client.get("/api/images/99/mesh?format=binary").status_code == 404


def test_one_images_quality_over_its_tracks(client, head):
    """Issue 38: the page's review mode needs an image's F_Q."""
    truth = known_head(head)
    for k, track in enumerate(["ann1", "ann2", "ann3"]):
        pins = pins_of(head, truth, 12, seed=k, noise=1.0 + k)
        r = client.put(f"/api/images/1/pins?track={track}", json={"pins": pins, "base_version": 0})
        assert r.status_code == 200
    q = client.get("/api/images/1/quality").json()
    assert q["image"] == 1 and q["tracks"] == ["ann1", "ann2", "ann3"]
    pins = q["modes"]["pins"]
    assert 0 < pins["fq"] < 0.1 and pins["annotators"] == ["ann1", "ann2", "ann3"]
    assert pins["best"] in pins["annotators"] and q["modes"]["points68"] is None
    two = client.get("/api/images/1/quality?track=ann1&track=ann2").json()["modes"]["pins"]
    assert two["best"] is None and two["best_undecided"] is True
    r = client.get("/api/images/1/quality?track=nobody")
    assert r.status_code == 422 and "no track named 'nobody'" in r.json()["detail"]
    assert client.get("/api/images/2/quality").json()["modes"]["pins"] is None


def test_a_review_accepts_or_sends_back_with_a_comment(client, head):
    """Issue 38, review: accept marks the labelling done; reject needs a comment and sends
    it back to in progress; both are signed edits, kept in the history, version-checked."""
    pins = pins_of(head, known_head(head), count=8)
    v = client.put("/api/images/1/pins", json={"pins": pins, "base_version": 0}).json()["version"]
    r = client.put("/api/images/1/review", json={"verdict": "reject", "base_version": v})
    assert r.status_code == 422 and "what to fix" in r.text
    r = client.put(
        "/api/images/1/review",
        json={"verdict": "reject", "comment": "the chin is too low", "base_version": v},
    )
    a = r.json()
    assert r.status_code == 200 and a["status"] == "in_progress"
    assert a["review"] == {
        "verdict": "reject", "comment": "the chin is too low", "by": ANNOTATOR, "version": v,
    }  # fmt: skip
    stale = client.put("/api/images/1/review", json={"verdict": "accept", "base_version": v})
    assert stale.status_code == 409
    a = client.put(
        "/api/images/1/review", json={"verdict": "accept", "base_version": a["version"]}
    ).json()
    assert a["status"] == "done" and a["review"]["verdict"] == "accept"
    kinds = [e["kind"] for e in client.get("/api/images/1/history").json()]
    assert kinds[-2:] == ["review", "review"]
    anonymous = client.put(
        "/api/images/1/review",
        json={"verdict": "accept", "base_version": a["version"]},
        headers={"X-Annotator": ""},
    )
    assert anonymous.status_code == 422


def test_the_annotator_chooses_the_face_of_a_group_photo(tmp_path):
    """Issue 38, defect 9: on a photo of several faces the pre-annotation took the highest
    score. The suggestion lists every face; a suggestion for a chosen box replaces it (its
    markers with it)."""
    import skimage.data

    from dad3dheads.cli.main import main

    face = np.asarray(skimage.data.astronaut())[:300, 80:400]
    group = np.concatenate([face, face[:, ::-1]], axis=1)  # two faces side by side
    Image.fromarray(group).save(tmp_path / "group.png")
    assert main(["annotate", "init", str(tmp_path / "p"), "--images", str(tmp_path)]) == 0
    headers = {"X-Annotator": ANNOTATOR}
    with TestClient(create_app(tmp_path / "p"), headers=headers) as client:
        first = client.get("/api/images/1").json()["suggestions"][0]
        assert len(first["faces"]) == 2
        other = next(f for f in first["faces"] if abs(f["bbox"][0] - first["bbox"][0]) > 50)
        r = client.post("/api/images/1/suggest", json={"box": other["bbox"]})
        assert r.status_code == 200, r.text
        again = r.json()["suggestions"][0]
        assert again["chosen"] and abs(again["bbox"][0] - other["bbox"][0]) < 20
        moved = np.abs(np.array(again["landmarks_68"]) - np.array(first["landmarks_68"]))
        assert moved[:, 0].mean() > 100  # the markers moved to the other face
        bad = client.post("/api/images/1/suggest", json={"box": [5000, 0, 40, 40]})
        assert bad.status_code == 422 and "outside" in bad.text
        assert client.post("/api/images/1/suggest").status_code == 200  # the best face again


def test_a_thumbnail_is_a_small_jpeg(client):
    r = client.get("/api/images/1/thumb")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    im = Image.open(io.BytesIO(r.content))
    assert max(im.size) == 96 and im.format == "JPEG"
    assert client.get("/api/images/99/thumb").status_code == 404


@pytest.mark.parametrize("image", [1, 2])
def test_moving_one_suggested_point_moves_that_point_not_the_head(real_project, tmp_path, image):
    """Issue 38: a suggested lower-lip point dragged 8 px down moved the whole head 8 px (a
    rigid fit to one pin). The pre-annotation's other landmarks now anchor the fit
    (ANCHOR_WEIGHT each): the eyes stay within a pixel, the lip follows the pin."""
    import shutil

    proj = tmp_path / "p"
    shutil.copytree(real_project, proj)
    with TestClient(create_app(proj), headers={"X-Annotator": ANNOTATOR}) as c:
        (s,) = c.get(f"/api/images/{image}").json()["suggestions"]
        prior = np.asarray(s["fit"]["landmarks_68"])
        lip = {**s["pins"][57], "y": s["pins"][57]["y"] + 8.0}
        fit = c.put(f"/api/images/{image}/pins", json={"pins": [lip], "base_version": 0})
        assert fit.status_code == 200, fit.text
        lm = np.asarray(fit.json()["fit"]["landmarks_68"])
        eyes = np.linalg.norm(lm[36:48] - prior[36:48], axis=1)
        assert eyes.max() < 1.0, eyes
        assert lm[57, 1] - prior[57, 1] > 3.0  # the lip went down
        assert len(fit.json()["fit"]["residuals_px"]) == 1  # the annotator's pins only


def test_team_accounts_sign_edits_and_assignments_hold(project, tmp_path):
    """Issue 38, users: `annotate user add` prints a token once; that token names its
    member on every edit (X-Annotator is ignored); an annotator may edit only the images
    assigned to them (or unassigned ones) and not review; a reviewer may do both; a bad
    token is a 401 on a server that needs one."""
    import contextlib as _contextlib
    import io as _io

    from dad3dheads.cli.main import main

    def add(name, role):
        out = _io.StringIO()
        with _contextlib.redirect_stdout(out):
            assert main(["annotate", "user", "add", str(project), name, "--role", role]) == 0
        return out.getvalue().rsplit(" ", 1)[-1].strip()

    ann, rev = add("ana", "annotator"), add("rui", "reviewer")
    assert main(["annotate", "user", "add", str(project), "ana"]) == 1  # exists
    assert main(["annotate", "assign", str(project), "--to", "rui", "--images", "2-3"]) == 0
    assert main(["annotate", "assign", str(project), "--to", "nobody", "--images", "1"]) == 1
    assert main(["annotate", "assign", str(project), "--to", "ana", "--images", "9"]) == 1
    with TestClient(create_app(project, token="the-servers-own-token-0123456789")) as c:
        as_ana = {"X-Dad3d-Token": ann, "X-Annotator": "someone else"}
        info = c.get("/api/info", headers=as_ana).json()
        assert info["user"] == {"name": "ana", "role": "annotator"}
        listing = c.get("/api/images", headers=as_ana).json()
        assert [i["assigned_to"] for i in listing] == [None, "rui", "rui"]
        pins = [{"vertex": 10, "x": 30.0, "y": 40.0}]
        r = c.put("/api/images/1/pins", json={"pins": pins, "base_version": 0}, headers=as_ana)
        assert r.status_code == 200
        (edit,) = c.get("/api/images/1/history", headers=as_ana).json()[-1:]
        assert edit["annotator"] == "ana"  # the account, not the header
        r = c.put("/api/images/2/pins", json={"pins": pins, "base_version": 0}, headers=as_ana)
        assert r.status_code == 403 and "assigned to rui" in r.text
        review = {"verdict": "accept", "base_version": 1}
        r = c.put("/api/images/1/review", json=review, headers=as_ana)
        assert r.status_code == 403 and "reviewer" in r.text
        as_rui = {"X-Dad3d-Token": rev}
        assert c.put("/api/images/1/review", json=review, headers=as_rui).status_code == 200
        r = c.put("/api/images/2/pins", json={"pins": pins, "base_version": 0}, headers=as_rui)
        assert r.status_code == 200
        assert c.get("/api/info", headers={"X-Dad3d-Token": "wrong"}).status_code == 401
    assert main(["annotate", "user", "remove", str(project), "ana"]) == 0
    assert main(["annotate", "user", "remove", str(project), "ana"]) == 1
