"""``dad3d annotate``: the verbs, their one-line errors, and the token on a public address."""

from __future__ import annotations

import sys
import types

import pytest

from dad3dheads.annotate.server import is_loopback
from dad3dheads.cli.main import main

from .conftest import write_photos


def test_init_adds_photos_and_reports(tmp_path, capsys):
    write_photos(tmp_path / "photos", 2)
    argv = ["annotate", "init", str(tmp_path / "p"), "--images", str(tmp_path / "photos")]
    assert main([*argv, "--no-suggest"]) == 0
    assert "added 2 image(s)" in capsys.readouterr().out
    assert main([*argv, "--no-suggest"]) == 0
    assert "added 0 image(s), 2 already present" in capsys.readouterr().out


def test_bad_input_is_one_line(tmp_path, capsys):
    write_photos(tmp_path / "photos", 1)
    (tmp_path / "photos" / "broken.jpg").write_bytes(b"\xff\xd8 not really")
    argv = ["annotate", "init", str(tmp_path / "p"), "--images", str(tmp_path / "photos")]
    assert main([*argv, "--no-suggest"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("dad3d annotate: error: ") and "broken.jpg" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "p").exists()
    for verb in (["serve", str(tmp_path)], ["quality", str(tmp_path)]):
        assert main(["annotate", *verb]) == 1
        assert "not an annotation project" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["annotate", "serve", str(tmp_path), "--port", "70000"])
    assert "a port is 1 to 65535" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["annotate", "export", str(tmp_path), "--out", "x", "--track", "a/b"])
    assert "a track name" in capsys.readouterr().err


def test_serve_makes_a_token_off_loopback(project, monkeypatch, capsys):
    seen = {}

    def fake_run(app, host, port, log_level, **kw):
        seen.update(app=app, host=host, port=port)

    monkeypatch.setitem(sys.modules, "uvicorn", types.SimpleNamespace(run=fake_run))
    assert main(["annotate", "serve", str(project), "--host", "0.0.0.0", "--port", "9999"]) == 0
    out = capsys.readouterr().out
    token = out.split("token: ", 1)[1].split()[0]
    assert len(token) >= 24 and f"?token={token}" in out
    from fastapi.testclient import TestClient

    with TestClient(seen["app"]) as c:
        assert c.get("/api/info").status_code == 401
        assert c.get("/api/info", headers={"X-Dad3d-Token": token}).status_code == 200
    assert main(["annotate", "serve", str(project)]) == 0  # loopback: no token
    assert "token:" not in capsys.readouterr().out
    with TestClient(seen["app"], base_url="http://127.0.0.1:8765") as c:
        assert c.get("/api/info").status_code == 200


@pytest.mark.parametrize(
    "host, loopback",
    [("127.0.0.1", True), ("localhost", True), ("::1", True), ("0.0.0.0", False),
     ("192.168.1.5", False), ("example.org", False)],
)  # fmt: skip
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


@pytest.mark.parametrize("token", ["", "short", " " * 20, "a" * 15, "a" * 15 + " "])
def test_serve_refuses_an_empty_or_short_token(project, monkeypatch, capsys, token):
    """An unset "$VAR" as --token must not serve an open API (issue 36, S1)."""
    ran = []
    monkeypatch.setitem(
        sys.modules, "uvicorn", types.SimpleNamespace(run=lambda *a, **k: ran.append(1))
    )
    with pytest.raises(SystemExit) as exc:
        main(["annotate", "serve", str(project), "--host", "0.0.0.0", "--token", token])
    assert exc.value.code == 2 and not ran
    assert "a token is at least 16" in capsys.readouterr().err


def test_an_app_with_an_empty_token_is_refused(project):
    from dad3dheads.annotate.server import create_app

    with pytest.raises(ValueError, match="empty token"):
        create_app(project, token="")


def test_serve_accepts_its_own_loopback_address_and_says_if_a_token_is_needed(
    project, monkeypatch, capsys
):
    """M8: --host 127.0.0.2 refused every request; M9: /api/info lacked token_required and
    the 0.0.0.0 URL was printed as such."""
    from fastapi.testclient import TestClient

    seen = {}
    monkeypatch.setitem(
        sys.modules, "uvicorn", types.SimpleNamespace(run=lambda app, **k: seen.update(app=app))
    )
    assert main(["annotate", "serve", str(project), "--host", "127.0.0.2"]) == 0
    with TestClient(seen["app"], base_url="http://127.0.0.2:8765") as c:
        r = c.get("/api/info")
        assert r.status_code == 200 and r.json()["token_required"] is False
    assert main(["annotate", "serve", str(project), "--host", "0.0.0.0"]) == 0
    out = capsys.readouterr().out
    assert "http://0.0.0.0" not in out
    token = out.split("token: ", 1)[1].split()[0]
    with TestClient(seen["app"]) as c:
        info = c.get("/api/info", headers={"X-Dad3d-Token": token}).json()
        assert info["token_required"] is True


def test_a_damaged_store_or_project_file_is_named(project, tmp_path, capsys):
    """Issue 36, S7 / M10: a truncated or empty annotations.sqlite, or a project.json without
    head_model, gave tracebacks (or, empty, a silently empty project)."""
    import json
    import shutil

    for damage, message in [
        (lambda d: (d / "annotations.sqlite").write_bytes(b""), "empty (0 bytes)"),
        (
            lambda d: (d / "annotations.sqlite").write_bytes(
                (d / "annotations.sqlite").read_bytes()[:700]
            ),
            "not a readable annotation store",
        ),
        (
            lambda d: (d / "project.json").write_text(
                json.dumps({k: v for k, v in json.loads((d / "project.json").read_text()).items()
                            if k != "head_model"})
            ),
            "'head_model' must name",
        ),
    ]:  # fmt: skip
        d = tmp_path / f"copy{len(list(tmp_path.iterdir()))}"
        shutil.copytree(project, d)
        for extra in ("annotations.sqlite-wal", "annotations.sqlite-shm"):
            (d / extra).unlink(missing_ok=True)
        damage(d)
        assert main(["annotate", "quality", str(d)]) == 1
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err


def test_a_read_only_project_reads_and_refuses_writes_by_name(
    project, tmp_path, monkeypatch, capsys
):
    """Issue 36, S6: quality / export on a read-only project crashed ("unable to open
    database file"); a write must say the project is read-only."""
    import os
    import shutil

    d = tmp_path / "ro"
    shutil.copytree(project, d)
    real = os.access
    monkeypatch.setattr(
        os,
        "access",
        lambda p, mode, **k: False if mode == os.W_OK and str(d) in str(p) else real(p, mode, **k),
    )
    assert main(["annotate", "quality", str(d)]) == 0
    capsys.readouterr()
    from dad3dheads.annotate.project import Project

    store = Project.open(d).store
    assert store.read_only and store.images()
    with pytest.raises(ValueError, match="is read-only"):
        store.add_images([])


def test_a_busy_port_is_said_before_anything_is_printed(project, monkeypatch, capsys):
    """Issue 36, M7: serve printed its URL and token before binding; a port in use then
    exited 3, a code the docs do not list."""
    import socket

    ran = []
    monkeypatch.setitem(
        sys.modules, "uvicorn", types.SimpleNamespace(run=lambda *a, **k: ran.append(k))
    )
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    try:
        assert main(["annotate", "serve", str(project), "--port", str(port)]) == 1
    finally:
        busy.close()
    out, err = capsys.readouterr()
    assert f"127.0.0.1:{port}: cannot listen there" in err and "serving" not in out and not ran
    assert main(["annotate", "serve", str(project), "--port", str(port)]) == 0  # now free
    assert ran and "fd" in ran[0]


def test_a_damaged_annotation_row_is_named_and_the_others_still_serve(project, tmp_path, head):
    """Issue 36, S7: a bad JSON row made GET /api/images a 500."""
    import shutil
    import sqlite3

    from fastapi.testclient import TestClient

    from dad3dheads.annotate.project import Project
    from dad3dheads.annotate.server import create_app
    from dad3dheads.annotate.service import AnnotationService
    from tests.annotate.conftest import known_head, pins_of

    d = tmp_path / "p"
    shutil.copytree(project, d)
    s = AnnotationService(Project.open(d))
    truth = known_head(head)
    s.put_pins(1, "main", pins_of(head, truth, 10), 0, "ann")
    s.put_pins(2, "main", pins_of(head, truth, 10), 0, "ann")
    s.store.close()
    with sqlite3.connect(d / "annotations.sqlite") as conn:
        conn.execute("UPDATE annotations SET state = '{broken' WHERE image_id = 1")
    with TestClient(create_app(d), base_url="http://127.0.0.1:8765") as c:
        listing = c.get("/api/images")
        assert listing.status_code == 200
        by_id = {im["id"]: im for im in listing.json()}
        assert by_id[1]["status"] == "damaged" and by_id[2]["status"] != "damaged"
        one = c.get("/api/images/1")
        assert one.status_code == 422 and "image 1" in one.json()["detail"]
        assert c.get("/api/images/2").status_code == 200
