"""The annotation store: every edit kept, in SQLite (one file per project, the default)
or PostgreSQL (a team's server: ``init --database postgresql://...``).

Tables (``docs/annotate.md``): ``images`` (the project's photos), ``annotations``
(the current state and version per ``(image_id, track)``), ``edits`` (the
append-only history: triggers refuse UPDATE and DELETE) and ``suggestions``
(the model's pre-annotation per image).

Why SQLite in WAL mode with ``synchronous=FULL``: an edit acknowledged to a
client is committed to disk before the answer leaves, so killing the server
(even ``kill -9``) loses nothing acknowledged, and readers never wait for a
writer. One transaction per edit (``BEGIN IMMEDIATE``): the version check, the
history row and the new head are written together or not at all; a stale
``base_version`` raises :class:`ConflictError` carrying the current version, so two
annotators never overwrite each other silently. On PostgreSQL the same holds with
one ``BEGIN`` ... ``COMMIT`` per edit, the image's row locked first (so the version
read is the one the edit replaces) and ``synchronous_commit`` on; the two back ends'
differences are :mod:`.database`'s.

Undo and redo are edits too, computed from the stored history. Each edit row
keeps ``undo_to`` and ``redo_to`` (versions of the same annotation):

* a normal edit on head ``h``: ``undo_to = h``, ``redo_to = NULL``;
* undo on head ``h`` with ``u = h.undo_to``: the new row has ``state(u)``,
  ``undo_to = u.undo_to``, ``redo_to = h``;
* redo on head ``h`` with ``r = h.redo_to``: ``state(r)``, ``undo_to =
  r.undo_to``, ``redo_to = r.redo_to``.

Version 0 of an annotation is its initial state (row kind ``init``), written
with its first edit; before that, reads return the initial state at version 0.
The store keeps one connection per thread (FastAPI runs sync endpoints in a
thread pool; a SQLite connection must not be shared between threads).
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import InputError
from .database import PostgresDriver, SqliteDriver, StoreUnavailableError, is_database_url
from .schema import (
    STATUSES,
    ConflictError,
    Head,
    ImageRow,
    NotFoundError,
    dumps,
    initial_state,
    now,
)

log = logging.getLogger(__name__)

__all__ = [
    "STATUSES",
    "ConflictError",
    "Head",
    "ImageRow",
    "NotFoundError",
    "Store",
    "StoreUnavailableError",
    "initial_state",
    "now",
]

#: an ``images`` row's columns, in :class:`ImageRow`'s order
_IMAGE_COLUMNS = "id, file, sha256, original_name, width, height, added_at"


class Store:
    """The project's store (module docstring).

    Args:
        path: ``PROJECT/annotations.sqlite``, or a PostgreSQL URL
            (``postgresql://user@host/dbname``; its password is never shown).
        create: make the file and its tables if missing (otherwise a missing
            file is an :class:`~dad3dheads.errors.InputError`); on PostgreSQL, make the
            tables in a database that has none.
        project_id: (PostgreSQL) the project's ``store_id``: a database holding another
            project's store is refused.
    """

    def __init__(
        self, path: str | Path, *, create: bool = False, project_id: str | None = None
    ) -> None:
        self._driver: SqliteDriver | PostgresDriver
        if isinstance(path, str) and is_database_url(path):
            self._driver = PostgresDriver(path, create=create, project_id=project_id)
        else:
            self._driver = SqliteDriver(Path(path), create=create)
        #: the SQLite file (None on PostgreSQL)
        self.path: Path | None = self._driver.path
        #: where the store is, as shown in messages: the file, or the URL without password
        self.location = self._driver.where
        #: ``sqlite`` or ``postgresql``
        self.backend = self._driver.kind
        #: a store (or its folder) this process may not write is opened read-only: reading
        #: verbs work, and a write says so (:meth:`_write`)
        self.read_only = self._driver.read_only
        self._local = threading.local()
        self._lock = threading.Lock()
        self._all: list[Any] = []
        try:
            self._driver.setup(self._conn(), create=create, project_id=project_id)
        except BaseException:
            self.close()
            raise
        if isinstance(self._driver, PostgresDriver):
            self._driver.serving = True

    # ------------------------------------------------------------------ connections
    def _conn(self) -> Any:
        """This thread's connection (``sqlite3.Connection``, or the PostgreSQL driver's,
        which takes the same ``?`` placeholders)."""
        conn = getattr(self._local, "conn", None)
        if conn is None or not self._driver.usable(conn):
            conn = self._driver.connect()
            self._local.conn = conn
            with self._lock:
                self._all.append(conn)
        return conn

    @contextmanager
    def _write(self) -> Iterator[Any]:
        """One write transaction (SQLite: ``BEGIN IMMEDIATE``, the write lock from the
        start, so the version read inside it is the one the write replaces; PostgreSQL:
        ``BEGIN``, then the callers lock what they change)."""
        if self.read_only:
            raise InputError(f"{self._where_folder()} is read-only: this needs to write to it")
        conn = self._conn()
        self._driver.begin(conn)
        try:
            yield conn
        except BaseException:
            # a connection lost mid-transaction has rolled back already
            with contextlib.suppress(StoreUnavailableError):
                conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    def _where_folder(self) -> str:
        return str(self.path.parent) if self.path is not None else self.location

    def close(self) -> None:
        """Close every thread's connection."""
        with self._lock:
            for conn in self._all:
                conn.close()
            self._all.clear()
        self._local = threading.local()

    # ------------------------------------------------------------------ images
    def add_images(
        self, rows: list[ImageRow], suggestions: dict[str, dict[str, Any]] | None = None
    ) -> list[ImageRow]:
        """Insert images (``id`` ignored) whose ``sha256`` is new, with their suggestions
        (by ``sha256``), in one transaction; return the rows inserted, with their ids."""
        added: list[ImageRow] = []
        with self._write() as conn:
            self._driver.lock_images(conn)
            for r in rows:
                if conn.execute("SELECT 1 FROM images WHERE sha256 = ?", (r.sha256,)).fetchone():
                    continue
                new_id = self._driver.insert_id(
                    conn,
                    "INSERT INTO images (file, sha256, original_name, width, height, added_at)"
                    " VALUES (?, ?, ?, ?, ?, ?)",
                    _fields(r),
                )
                row = ImageRow(new_id, *_fields(r))
                added.append(row)
                if suggestions and r.sha256 in suggestions:
                    self._put_suggestion(conn, row.id, suggestions[r.sha256])
        return added

    def image(self, image_id: int) -> ImageRow:
        if not 0 <= image_id < 2**63:  # beyond SQLite's integers: no such image either
            raise NotFoundError(f"no image {image_id}")
        row = (
            self._conn()
            .execute(f"SELECT {_IMAGE_COLUMNS} FROM images WHERE id = ?", (image_id,))
            .fetchone()
        )
        if row is None:
            raise NotFoundError(f"no image {image_id}")
        return ImageRow(*row)

    def image_by_sha(self, sha256: str) -> ImageRow | None:
        row = (
            self._conn()
            .execute(f"SELECT {_IMAGE_COLUMNS} FROM images WHERE sha256 = ?", (sha256,))
            .fetchone()
        )
        return None if row is None else ImageRow(*row)

    def images(self) -> list[ImageRow]:
        rows = self._conn().execute(f"SELECT {_IMAGE_COLUMNS} FROM images ORDER BY id").fetchall()
        return [ImageRow(*r) for r in rows]

    # ------------------------------------------------------------------ suggestions
    def _put_suggestion(self, conn: Any, image_id: int, s: dict[str, Any]) -> None:
        conn.execute(self._driver.UPSERT_SUGGESTION, (image_id, dumps(s), now()))

    def set_suggestion(self, image_id: int, suggestion: dict[str, Any]) -> None:
        """Store (replace) an image's pre-annotation."""
        self.image(image_id)
        with self._write() as conn:
            self._put_suggestion(conn, image_id, suggestion)

    def suggestion(self, image_id: int) -> dict[str, Any] | None:
        row = (
            self._conn()
            .execute("SELECT suggestion FROM suggestions WHERE image_id = ?", (image_id,))
            .fetchone()
        )
        return None if row is None else dict(json.loads(row[0]))

    # ------------------------------------------------------------------ annotations
    def head(self, image_id: int, track: str) -> Head:
        """The current version and state (version 0, the initial state, before any edit)."""
        self.image(image_id)
        return self._head(self._conn(), image_id, track)

    def _head(self, conn: Any, image_id: int, track: str) -> Head:
        row = conn.execute(
            "SELECT a.version, a.state, e.undo_to, e.redo_to FROM annotations a"
            " JOIN edits e ON e.image_id = a.image_id AND e.track = a.track"
            " AND e.version = a.version WHERE a.image_id = ? AND a.track = ?",
            (image_id, track),
        ).fetchone()
        if row is None:
            return Head(image_id, track, 0, initial_state())
        return Head(image_id, track, row[0], self._state(row[1], image_id, track), row[2], row[3])

    def _state(self, text: Any, image_id: int, track: str) -> dict[str, Any]:
        """A stored state; a damaged row is an ``InputError`` naming the store and row."""
        try:
            state = json.loads(text)
        except (TypeError, ValueError):
            state = None
        if not isinstance(state, dict):
            raise InputError(
                f"{self.location}: the annotation of image {image_id} in track {track!r} is "
                "damaged (not a JSON object); restore the store from a copy"
            )
        return state

    def heads(self, track: str) -> dict[int, tuple[int, dict[str, Any]]]:
        """``{image_id: (version, state)}`` of the annotations ``track`` has. A damaged
        row is listed with status ``damaged`` (and its error) so the others still serve."""
        rows = self._conn().execute(
            "SELECT image_id, version, state FROM annotations WHERE track = ?", (track,)
        )
        out: dict[int, tuple[int, dict[str, Any]]] = {}
        for image_id, version, text in rows:
            try:
                out[image_id] = (version, self._state(text, image_id, track))
            except InputError as exc:
                log.error("%s", exc)
                out[image_id] = (version, {"status": "damaged", "error": str(exc)})
        return out

    # ------------------------------------------------------------ team: users, assignments

    def add_user(self, name: str, token_sha256: str, role: str) -> None:
        """A team member: ``name`` (unique), the SHA-256 of their token, their role."""
        with self._write() as conn:
            if conn.execute("SELECT 1 FROM users WHERE name = ?", (name,)).fetchone():
                raise InputError(f"user {name!r} exists: remove it first to give a new token")
            conn.execute(
                "INSERT INTO users (name, token_sha256, role, created_at) VALUES (?, ?, ?, ?)",
                (name, token_sha256, role, now()),
            )

    def remove_user(self, name: str) -> bool:
        """Remove a team member (their edits stay, signed with their name)."""
        with self._write() as conn:
            gone = conn.execute("SELECT 1 FROM users WHERE name = ?", (name,)).fetchone()
            conn.execute("DELETE FROM users WHERE name = ?", (name,))
        return gone is not None

    def users(self) -> list[tuple[str, str]]:
        """``(name, role)`` of every team member, by name."""
        rows = self._conn().execute("SELECT name, role FROM users").fetchall()
        return sorted((str(n), str(r)) for n, r in rows)

    def user_by_token(self, token_sha256: str) -> tuple[str, str] | None:
        """``(name, role)`` of the member whose token has this SHA-256."""
        row = (
            self._conn()
            .execute("SELECT name, role FROM users WHERE token_sha256 = ?", (token_sha256,))
            .fetchone()
        )
        return None if row is None else (str(row[0]), str(row[1]))

    def assign(self, image_ids: list[int], annotator: str | None) -> None:
        """Assign images to ``annotator`` (``None``: unassign them), in one transaction."""
        for i in image_ids:
            self.image(i)
        with self._write() as conn:
            for i in image_ids:
                conn.execute("DELETE FROM assignments WHERE image_id = ?", (i,))
                if annotator is not None:
                    conn.execute(
                        "INSERT INTO assignments (image_id, annotator, assigned_at)"
                        " VALUES (?, ?, ?)",
                        (i, annotator, now()),
                    )

    def assignee(self, image_id: int) -> str | None:
        """The annotator ``image_id`` is assigned to, if any."""
        row = (
            self._conn()
            .execute("SELECT annotator FROM assignments WHERE image_id = ?", (image_id,))
            .fetchone()
        )
        return None if row is None else str(row[0])

    def assignments(self) -> dict[int, str]:
        """Image id -> the annotator it is assigned to."""
        rows = self._conn().execute("SELECT image_id, annotator FROM assignments").fetchall()
        return {int(i): str(a) for i, a in rows}

    def tracks(self) -> list[str]:
        """Every track with at least one edit, sorted."""
        rows = self._conn().execute("SELECT DISTINCT track FROM annotations")
        return sorted(r[0] for r in rows)  # in Python: one order whatever the collation

    def edit(
        self,
        image_id: int,
        track: str,
        base_version: int,
        kind: str,
        payload: dict[str, Any],
        state: dict[str, Any],
        annotator: str,
        client_id: str | None = None,
    ) -> Head:
        """Apply a normal edit: ``state`` becomes the head at ``base_version + 1``.

        Raises:
            ConflictError: ``base_version`` is not the current version.
            NotFoundError: no such image.
        """
        self.image(image_id)
        with self._write() as conn:
            self._driver.lock_image(conn, image_id)
            replay = self._replay(conn, image_id, track, client_id)
            if replay is not None:
                return replay
            h = self._checked_head(conn, image_id, track, base_version)
            return self._append(conn, h, kind, payload, state, annotator, client_id, h.version)

    def undo(
        self, image_id: int, track: str, base_version: int, annotator: str, client_id: str | None
    ) -> Head:
        """Go back one step (module docstring); :class:`ConflictError` if there is none."""
        return self._travel(image_id, track, base_version, annotator, client_id, "undo")

    def redo(
        self, image_id: int, track: str, base_version: int, annotator: str, client_id: str | None
    ) -> Head:
        """Re-apply the step last undone; :class:`ConflictError` if there is none."""
        return self._travel(image_id, track, base_version, annotator, client_id, "redo")

    def _travel(
        self,
        image_id: int,
        track: str,
        base_version: int,
        annotator: str,
        client_id: str | None,
        kind: str,
    ) -> Head:
        self.image(image_id)
        with self._write() as conn:
            self._driver.lock_image(conn, image_id)
            replay = self._replay(conn, image_id, track, client_id)
            if replay is not None:
                return replay
            h = self._checked_head(conn, image_id, track, base_version)
            target = h.undo_to if kind == "undo" else h.redo_to
            if target is None:
                raise ConflictError(f"nothing to {kind} at version {h.version}", h.version)
            t = conn.execute(
                "SELECT state, undo_to, redo_to FROM edits"
                " WHERE image_id = ? AND track = ? AND version = ?",
                (image_id, track, target),
            ).fetchone()
            state = json.loads(t[0])
            undo_to, redo_to = (t[1], h.version) if kind == "undo" else (t[1], t[2])
            payload = {"to_version": target}
            return self._append(
                conn, h, kind, payload, state, annotator, client_id, undo_to, redo_to
            )

    def applied(self, image_id: int, track: str, client_id: str) -> bool:
        """Whether an edit with this ``client_id`` is stored for the annotation."""
        row = (
            self._conn()
            .execute(
                "SELECT 1 FROM edits WHERE image_id = ? AND track = ? AND client_id = ?",
                (image_id, track, client_id),
            )
            .fetchone()
        )
        return row is not None

    def _replay(self, conn: Any, image_id: int, track: str, client_id: str | None) -> Head | None:
        """The current head, marked replayed, when an edit with ``client_id`` is stored
        already (a client retrying a request whose answer it lost)."""
        if client_id is None:
            return None
        row = conn.execute(
            "SELECT 1 FROM edits WHERE image_id = ? AND track = ? AND client_id = ?",
            (image_id, track, client_id),
        ).fetchone()
        if row is None:
            return None
        h = self._head(conn, image_id, track)
        return Head(h.image_id, h.track, h.version, h.state, h.undo_to, h.redo_to, replayed=True)

    def _checked_head(self, conn: Any, image_id: int, track: str, base_version: int) -> Head:
        """The head, its version 0 row written first if the annotation is new; raises
        :class:`ConflictError` unless its version is ``base_version``."""
        h = self._head(conn, image_id, track)
        if h.version != base_version:
            raise ConflictError(
                f"image {image_id} track {track!r} is at version {h.version}, not "
                f"{base_version}: reload it and edit again",
                h.version,
            )
        if (
            h.version == 0
            and not conn.execute(
                "SELECT 1 FROM annotations WHERE image_id = ? AND track = ?", (image_id, track)
            ).fetchone()
        ):
            stamp = now()
            conn.execute(
                "INSERT INTO edits (image_id, track, version, annotator, kind, payload, state,"
                " undo_to, redo_to, created_at) VALUES (?, ?, 0, '', 'init', '{}', ?, NULL,"
                " NULL, ?)",
                (image_id, track, dumps(h.state), stamp),
            )
            conn.execute(
                "INSERT INTO annotations (image_id, track, version, state, updated_at)"
                " VALUES (?, ?, 0, ?, ?)",
                (image_id, track, dumps(h.state), stamp),
            )
        return h

    def _append(
        self,
        conn: Any,
        h: Head,
        kind: str,
        payload: dict[str, Any],
        state: dict[str, Any],
        annotator: str,
        client_id: str | None,
        undo_to: int | None,
        redo_to: int | None = None,
    ) -> Head:
        version, text, stamp = h.version + 1, dumps(state), now()
        conn.execute(
            "INSERT INTO edits (image_id, track, version, annotator, kind, payload, state,"
            " undo_to, redo_to, client_id, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                h.image_id,
                h.track,
                version,
                annotator,
                kind,
                dumps(payload),
                text,
                undo_to,
                redo_to,
                client_id,
                stamp,
            ),
        )
        conn.execute(
            "UPDATE annotations SET version = ?, state = ?, updated_at = ?"
            " WHERE image_id = ? AND track = ?",
            (version, text, stamp, h.image_id, h.track),
        )
        return Head(h.image_id, h.track, version, state, undo_to, redo_to)

    def history(self, image_id: int, track: str, with_states: bool = False) -> list[dict[str, Any]]:
        """The edits of one annotation, oldest first (version 0 included once written)."""
        self.image(image_id)
        rows = self._conn().execute(
            "SELECT version, annotator, kind, payload, state, undo_to, redo_to, client_id,"
            " created_at FROM edits WHERE image_id = ? AND track = ? ORDER BY version",
            (image_id, track),
        )
        out = []
        for r in rows:
            item = {
                "version": r[0],
                "annotator": r[1],
                "kind": r[2],
                "payload": json.loads(r[3]),
                "undo_to": r[5],
                "redo_to": r[6],
                "client_id": r[7],
                "created_at": r[8],
            }
            if with_states:
                item["state"] = json.loads(r[4])
            out.append(item)
        return out


def _fields(r: ImageRow) -> tuple[str, str, str, int, int, str]:
    return (r.file, r.sha256, r.original_name, r.width, r.height, r.added_at)
