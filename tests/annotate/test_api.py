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

from .conftest import H, W, known_head, pins_of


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
    assert hist[1]["annotator"] == "ann" and hist[2]["annotator"] == "anonymous"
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
    with TestClient(create_app(project)) as c:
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
