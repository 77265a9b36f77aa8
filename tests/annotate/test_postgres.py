"""A project on PostgreSQL from the command line: ``init --database`` and ``serve
--database``; the URL kept without its password and the password read from the
environment; bad URLs and databases refused in one line that names the URL without its
password (exit 1). The store's guarantees on PostgreSQL are test_store.py's and
test_durability.py's (both back ends)."""

from __future__ import annotations

import json
import threading

import httpx
import pytest

from dad3dheads.annotate.database import has_password, redact
from dad3dheads.annotate.project import Project
from dad3dheads.annotate.store import ImageRow, Store, now
from dad3dheads.cli.main import main

from .conftest import write_photos
from .postgres import PASSWORD, PASSWORD_USER
from .test_durability import LOAD


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("postgresql://alice:pw@db.lab:5432/heads", "postgresql://alice@db.lab:5432/heads"),
        ("postgres://alice:p%40ss@db/heads?sslmode=require", "postgres://alice@db/heads?sslmode=require"),
        ("postgresql://alice@db/heads?password=pw&sslmode=require", "postgresql://alice@db/heads?sslmode=require"),
        ("postgresql://:pw@/heads?host=/run/pg", "postgresql://@/heads?host=/run/pg"),
        ("postgresql://alice@db/heads", "postgresql://alice@db/heads"),
        ("postgresql:///heads?service=lab", "postgresql:///heads?service=lab"),
    ],
)  # fmt: skip
def test_a_url_is_shown_without_its_password(url, shown):
    assert redact(url) == shown
    assert has_password(url) == (url != shown)


@pytest.fixture
def no_password_env(monkeypatch, tmp_path):
    """No password from the environment or a password file this machine may have."""
    for name in ("PGPASSWORD", "PGSERVICE", "DAD3D_DATABASE_URL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("PGPASSFILE", str(tmp_path / "no-pgpass"))


def _one_line_error(capsys, *secrets: str) -> str:
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    for secret in secrets:
        assert secret not in out.out + out.err
    return lines[0]


def test_init_keeps_the_password_out_of_the_project(
    pg_cluster, tmp_path, capsys, monkeypatch, no_password_env
):
    name = pg_cluster.create_database(owner=PASSWORD_USER)
    url = pg_cluster.url(name, PASSWORD_USER, PASSWORD)
    photos = write_photos(tmp_path / "photos", 2)
    proj = tmp_path / "proj"
    assert main(["annotate", "init", str(proj), "--images", str(photos[0]), "--no-suggest",
                 "--database", url]) == 0  # fmt: skip
    out = capsys.readouterr()
    assert PASSWORD not in out.out + out.err
    assert "not kept" in out.err and redact(url) in out.out
    meta = json.loads((proj / "project.json").read_text())
    assert meta["database"] == redact(url) and meta["store_id"]
    assert PASSWORD not in (proj / "project.json").read_text()
    assert not (proj / "annotations.sqlite").exists()

    # without a password from anywhere: one line naming the URL without it
    assert main(["annotate", "quality", str(proj)]) == 1
    line = _one_line_error(capsys, PASSWORD)
    assert redact(url) in line and "password" in line

    monkeypatch.setenv("PGPASSWORD", PASSWORD)  # libpq reads it
    assert main(["annotate", "init", str(proj), "--images", str(photos[1]), "--no-suggest"]) == 0
    monkeypatch.delenv("PGPASSWORD")
    monkeypatch.setenv("DAD3D_DATABASE_URL", url)  # the whole URL, password included
    project = Project.open(proj)
    assert [r.original_name for r in project.store.images()] == ["photo0.png", "photo1.jpg"]
    assert project.store.location == redact(url)
    project.close()


def _photos(tmp_path):
    return str(write_photos(tmp_path / "photos", 1)[0])


def _foreign_tables(pg_cluster):
    url = pg_cluster.new_database()
    import psycopg

    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("CREATE TABLE images (x int)")
    return url, "not a dad3d annotation store (images)"


def _other_version(pg_cluster):
    url = pg_cluster.new_database()
    Store(url, create=True).close()
    import psycopg

    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("UPDATE dad3d_store SET value = '99' WHERE key = 'schema_version'")
    return url, "schema version '99'; this dad3d reads version 1"


def _other_project(pg_cluster):
    url = pg_cluster.new_database()
    s = Store(url, create=True, project_id="someone-else")
    s.add_images([ImageRow(0, "aa.png", "aa" * 32, "a.png", 10, 20, now())])
    s.close()
    return url, "holds another project's annotations"


@pytest.mark.parametrize(
    "case",
    [
        lambda c: ("postgresql://u:pw123456@/db?host=/nonexistent-dir", "cannot connect"),
        lambda c: ("mysql://u:pw123456@db.lab/heads", "expected a postgresql://"),
        lambda c: ("postgresql://u:pw123456@localhost:notaport/db", "cannot connect"),
        lambda c: (c.url("no_such_db", PASSWORD_USER, PASSWORD), '"no_such_db" does not exist'),
        _foreign_tables,
        _other_version,
        _other_project,
    ],
    ids=["unreachable", "not-postgresql", "bad-port", "missing-database", "foreign-tables",
         "other-version", "other-project"],
)  # fmt: skip
def test_a_bad_database_is_one_line_naming_it(case, pg_cluster, tmp_path, capsys, no_password_env):
    url, why = case(pg_cluster)
    proj = tmp_path / "proj"
    code = main(["annotate", "init", str(proj), "--images", _photos(tmp_path), "--no-suggest",
                 "--database", url])  # fmt: skip
    assert code == 1
    line = _one_line_error(capsys, "pw123456", PASSWORD)
    assert line.startswith("dad3d annotate: error: ")
    assert redact(url) in line and why in line, line
    assert not proj.exists()  # nothing made


def test_an_empty_store_left_by_a_failed_init_is_taken_over(pg_cluster, tmp_path):
    url = pg_cluster.new_database()
    Store(url, create=True, project_id="an-init-that-failed").close()
    assert main(["annotate", "init", str(tmp_path / "p"), "--images", _photos(tmp_path),
                 "--no-suggest", "--database", url]) == 0  # fmt: skip


def test_serve_takes_the_url_from_the_option_first(pg_cluster, tmp_path, capsys):
    url = pg_cluster.new_database()
    proj = tmp_path / "proj"
    assert main(["annotate", "init", str(proj), "--images", _photos(tmp_path), "--no-suggest",
                 "--database", url]) == 0  # fmt: skip
    capsys.readouterr()
    # a SQLite project takes no --database
    sqlite_proj = tmp_path / "sq"
    assert main(["annotate", "init", str(sqlite_proj), "--images", _photos(tmp_path),
                 "--no-suggest"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["annotate", "serve", str(sqlite_proj), "--database", url]) == 1
    assert "not in a database" in _one_line_error(capsys)
    # the URL kept no longer reaches the database: serve says so, --database overrides it
    meta = json.loads((proj / "project.json").read_text())
    meta["database"] = "postgresql://dad3d:pw123456@/gone?host=/nonexistent-dir"
    (proj / "project.json").write_text(json.dumps(meta))
    assert main(["annotate", "serve", str(proj)]) == 1
    assert "cannot connect" in _one_line_error(capsys, "pw123456")
    assert main(["annotate", "serve", str(proj), "--database", url.replace("/t_", "/x_")]) == 1
    assert "does not exist" in _one_line_error(capsys)

    with LOAD.ServerProcess(proj, LOAD.free_port(), ("--database", url)) as server:
        assert httpx.get(f"{server.url}/api/images", timeout=30).json()[0]["id"] == 1


def test_concurrent_adds_of_one_photo_add_it_once(pg_url):
    store = Store(pg_url, create=True)
    row = ImageRow(0, "bb.png", "bb" * 32, "b.png", 10, 20, now())
    added: list[int] = []

    def add() -> None:
        added.extend(r.id for r in store.add_images([row]))

    threads = [threading.Thread(target=add) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(added) == 1 and len(store.images()) == 1
    store.close()


def test_a_pg_dump_restores_the_store_with_its_guarantees(pg_cluster, tmp_path):
    """docs/annotate.md's backup: pg_dump -Fc while open, pg_restore into a new database."""
    import subprocess

    import psycopg

    url = pg_cluster.new_database()
    store = Store(url, create=True, project_id="p1")
    store.add_images([ImageRow(0, "aa.png", "aa" * 32, "a.png", 10, 20, now())])
    state = {"mode": "pins", "pins": [1], "points_68": None, "status": "todo",
             "attributes": {}, "fit": None}  # fmt: skip
    store.edit(1, "main", 0, "pins", {}, state, "ann", client_id="c1")
    dump = tmp_path / "heads.dump"
    subprocess.run([str(pg_cluster.bindir / "pg_dump"), "-Fc", "-f", str(dump), url], check=True)
    store.close()
    restored = pg_cluster.url(pg_cluster.create_database())
    subprocess.run([str(pg_cluster.bindir / "pg_restore"), "-d", restored, str(dump)], check=True)
    again = Store(restored, project_id="p1")  # the project's store_id came along
    assert [h["client_id"] for h in again.history(1, "main")] == [None, "c1"]
    assert again.edit(1, "main", 1, "pins", {}, state, "ann", client_id="c2").version == 2
    assert again.edit(1, "main", 1, "pins", {}, state, "ann", client_id="c1").replayed
    with pytest.raises(psycopg.errors.RaiseException, match="append-only"):
        again._conn().execute("DELETE FROM edits")
    again.close()


def test_a_bad_url_in_the_environment_is_named_as_from_there(pg_url, tmp_path, monkeypatch):
    proj = tmp_path / "proj"
    assert main(["annotate", "init", str(proj), "--images", _photos(tmp_path), "--no-suggest",
                 "--database", pg_url]) == 0  # fmt: skip
    monkeypatch.setenv("DAD3D_DATABASE_URL", "mysql://u:pw123456@db/x")
    with pytest.raises(ValueError, match=r"^DAD3D_DATABASE_URL: expected a postgresql://") as e:
        Project.open(proj)
    assert "pw123456" not in str(e.value)
    monkeypatch.delenv("DAD3D_DATABASE_URL")
    Project.open(proj).close()
