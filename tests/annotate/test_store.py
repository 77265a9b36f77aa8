"""The store, on both back ends (SQLite and PostgreSQL: ``backend``): versions, conflicts,
undo / redo chains from the history, an append-only history, replayed client ids and the
durability settings."""

from __future__ import annotations

import sqlite3
import threading

import pytest

from dad3dheads.annotate.store import ConflictError, ImageRow, NotFoundError, Store, now


@pytest.fixture
def store(backend, tmp_path, request):
    where = tmp_path / "a.sqlite" if backend == "sqlite" else request.getfixturevalue("pg_url")
    s = Store(where, create=True)
    assert s.backend == backend
    s.add_images([ImageRow(0, "aa.png", "aa" * 32, "a.png", 10, 20, now())])
    yield s
    s.close()


def _refusal(store) -> type[Exception]:
    """What the database raises when a trigger refuses a statement."""
    if store.backend == "sqlite":
        return sqlite3.DatabaseError
    import psycopg

    return psycopg.errors.RaiseException


def _state(n: int) -> dict:
    return {"mode": "pins", "pins": [n], "points_68": None, "status": "todo", "attributes": {},
            "fit": None}  # fmt: skip


def test_pragmas_are_the_durable_ones(tmp_path):
    store = Store(tmp_path / "a.sqlite", create=True)
    conn = store._conn()
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    store.close()


def test_postgres_commits_are_durable(pg_url):
    store = Store(pg_url, create=True)
    conn = store._conn()
    assert conn.execute("SHOW synchronous_commit").fetchone()[0] != "off"
    assert conn.execute("SHOW fsync").fetchone()[0] == "on"
    assert conn.execute("SHOW transaction_isolation").fetchone()[0] == "read committed"
    store.close()


def test_versions_count_up_and_a_stale_base_is_a_conflict(store):
    h = store.head(1, "main")
    assert (h.version, h.state["pins"], h.undo_to) == (0, [], None)
    h1 = store.edit(1, "main", 0, "pins", {}, _state(1), "ann")
    assert (h1.version, h1.undo_to, h1.redo_to) == (1, 0, None)
    with pytest.raises(ConflictError) as err:
        store.edit(1, "main", 0, "pins", {}, _state(2), "ann")
    assert err.value.version == 1
    assert store.head(1, "main").state["pins"] == [1]
    assert store.head(1, "other").version == 0  # tracks are independent
    with pytest.raises(NotFoundError):
        store.edit(2, "main", 0, "pins", {}, _state(1), "ann")


def test_undo_redo_chains_follow_the_history(store):
    store.edit(1, "main", 0, "pins", {}, _state(1), "a")  # v1
    store.edit(1, "main", 1, "pins", {}, _state(2), "a")  # v2
    u1 = store.undo(1, "main", 2, "a", None)  # v3 = state(1)
    assert (u1.version, u1.state["pins"], u1.undo_to, u1.redo_to) == (3, [1], 0, 2)
    u2 = store.undo(1, "main", 3, "a", None)  # v4 = state(0)
    assert (u2.state["pins"], u2.undo_to, u2.redo_to) == ([], None, 3)
    with pytest.raises(ConflictError, match="nothing to undo"):
        store.undo(1, "main", 4, "a", None)
    r1 = store.redo(1, "main", 4, "a", None)  # v5 = state(1)
    assert (r1.state["pins"], r1.undo_to, r1.redo_to) == ([1], 0, 2)
    r2 = store.redo(1, "main", 5, "a", None)  # v6 = state(2)
    assert (r2.state["pins"], r2.undo_to, r2.redo_to) == ([2], 1, None)
    with pytest.raises(ConflictError, match="nothing to redo"):
        store.redo(1, "main", 6, "a", None)
    # an edit after an undo drops the redo branch; undo then goes back to the undone state
    store.undo(1, "main", 6, "a", None)  # v7 = state(1)
    e = store.edit(1, "main", 7, "pins", {}, _state(9), "a")  # v8
    assert (e.undo_to, e.redo_to) == (7, None)
    with pytest.raises(ConflictError):
        store.redo(1, "main", 8, "a", None)
    assert store.undo(1, "main", 8, "a", None).state["pins"] == [1]
    kinds = [h["kind"] for h in store.history(1, "main")]
    assert kinds == ["init", "pins", "pins", "undo", "undo", "redo", "redo", "undo", "pins", "undo"]


def test_the_history_is_append_only(store):
    store.edit(1, "main", 0, "pins", {}, _state(1), "a")
    conn = store._conn()
    with pytest.raises(_refusal(store), match="append-only: no UPDATE"):
        conn.execute("UPDATE edits SET annotator = 'mallory'")
    with pytest.raises(_refusal(store), match="append-only: no DELETE"):
        conn.execute("DELETE FROM edits")
    if store.backend == "postgresql":
        with pytest.raises(_refusal(store), match="append-only: no TRUNCATE"):
            conn.execute("TRUNCATE edits")
    assert [h["annotator"] for h in store.history(1, "main")] == ["", "a"]


def test_a_replayed_client_id_is_applied_once(store):
    h = store.edit(1, "main", 0, "pins", {}, _state(1), "a", client_id="x1")
    again = store.edit(1, "main", 0, "pins", {}, _state(1), "a", client_id="x1")
    assert again.replayed and again.version == h.version == 1
    assert len(store.history(1, "main")) == 2


def test_threads_never_lose_an_edit(store):
    """Writers on one annotation retry on conflict: every edit lands once, in order."""

    def worker(k: int) -> None:
        for i in range(10):
            while True:
                v = store.head(1, "main").version
                try:
                    store.edit(1, "main", v, "status", {"k": k, "i": i}, _state(k), "t")
                    break
                except ConflictError:
                    continue

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    hist = store.history(1, "main")
    assert [h["version"] for h in hist] == list(range(41))
    assert sorted((h["payload"]["k"], h["payload"]["i"]) for h in hist[1:]) == [
        (k, i) for k in range(4) for i in range(10)
    ]


def test_a_missing_store_is_an_input_error(tmp_path):
    with pytest.raises(ValueError, match="no annotation store"):
        Store(tmp_path / "none.sqlite")
