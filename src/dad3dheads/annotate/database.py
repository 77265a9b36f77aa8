"""The store's two back ends behind one thin interface: SQLite (the embedded default, one
file per project) and PostgreSQL (a team's shared server, through psycopg 3).

:class:`~dad3dheads.annotate.store.Store` writes its SQL once, with ``?`` placeholders,
and asks a driver only for what differs between the two:

============================ ========================== ==================================
what                         SQLite                     PostgreSQL
============================ ========================== ==================================
a write transaction          ``BEGIN IMMEDIATE`` (the   ``BEGIN`` (READ COMMITTED), then
                             file's write lock)         :meth:`lock_image`
serialising one image's      the write lock             ``SELECT ... FOR NO KEY UPDATE``
edits                                                   on its ``images`` row
adding images                the write lock             ``LOCK TABLE images IN SHARE ROW
                                                        EXCLUSIVE MODE`` (readers and
                                                        edits go on)
an inserted row's id         ``lastrowid``              ``RETURNING id``
durability                   WAL, ``synchronous=FULL``  ``synchronous_commit`` on (set if
                                                        the server has it off)
append-only ``edits``        triggers (``RAISE``)       triggers (PL/pgSQL), TRUNCATE too
============================ ========================== ==================================

Why two thin drivers and not SQLAlchemy: the store is a dozen short statements that
both databases read alike; what differs is transactions and locking, which an
abstraction layer would hide, not solve. The SQLite path stays the standard library
only (the base install), and psycopg is imported only when a ``postgresql://`` URL is
opened.

A database URL's password is never shown: :func:`redact` removes it (and a
``password=`` parameter) from every message and from what ``project.json`` keeps.
"""

from __future__ import annotations

import errno
import logging
import os
import re
import sqlite3
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from ..errors import InputError
from .schema import BUSY_TIMEOUT_MS, PG_SCHEMA, SCHEMA, STORE_SCHEMA_VERSION

__all__ = [
    "DATABASE_ENV",
    "PostgresDriver",
    "SqliteDriver",
    "StoreUnavailableError",
    "has_password",
    "is_database_url",
    "redact",
]

log = logging.getLogger(__name__)

#: the environment variable that may hold a PostgreSQL project's full URL (with its
#: password), read by ``serve`` and every verb that opens the project
DATABASE_ENV = "DAD3D_DATABASE_URL"
#: the URL schemes a store may be given
SCHEMES = ("postgresql", "postgres")
#: how long opening a connection may take before the server counts as unreachable (s)
CONNECT_TIMEOUT_S = 10
#: the tables of a store (a database holding some of them and no ``dad3d_store`` is
#: someone else's)
TABLES = ("images", "annotations", "edits", "suggestions")


class StoreUnavailableError(ConnectionError):
    """The database went away while serving (a restart, the network): a request fails
    with this (an ``OSError``: the server answers 500 with its message, which names the
    URL without its password) and the next one reconnects."""

    def __init__(self, message: str) -> None:
        super().__init__(errno.EIO, message)

    def __str__(self) -> str:
        return str(self.strerror)


def is_database_url(text: str | os.PathLike[str]) -> bool:
    """Whether ``text`` is a ``postgresql://`` (or ``postgres://``) URL."""
    return isinstance(text, str) and text.split("://", 1)[0].lower() in SCHEMES and "://" in text


def has_password(url: str) -> bool:
    """Whether ``url`` carries a password (in its user part or as ``password=``)."""
    return redact(url) != url


def redact(url: str) -> str:
    """``url`` without its password (``postgresql://alice:secret@db/x`` ->
    ``postgresql://alice@db/x``); a ``password=`` parameter is dropped too."""
    try:
        parts = urlsplit(url)
    except ValueError:
        return re.sub(r"//([^/@:]*):[^/@]*@", r"//\1@", url)
    netloc = parts.netloc
    if "@" in netloc:
        user, _, hosts = netloc.rpartition("@")
        netloc = f"{user.partition(':')[0]}@{hosts}"
    query = parts.query
    if query:
        pairs = parse_qsl(query, keep_blank_values=True)
        kept = [(k, v) for k, v in pairs if k.lower() != "password"]
        if len(kept) != len(pairs):
            query = urlencode(kept, safe="/")
    # by hand: urlunsplit drops the '//' of an empty host (postgresql:///db)
    out = f"{parts.scheme}://{netloc}{parts.path}"
    if query:
        out += f"?{query}"
    return out + (f"#{parts.fragment}" if parts.fragment else "")


def _one_line(exc: BaseException, secret: str | None = None) -> str:
    text = " ".join(str(exc).split())
    if secret:
        text = text.replace(secret, "***")
    return text or type(exc).__name__


def _password(url: str) -> str | None:
    try:
        parts = urlsplit(url)
    except ValueError:
        return None
    for k, v in parse_qsl(parts.query, keep_blank_values=True):
        if k.lower() == "password" and v:
            return v
    return parts.password or None


def _setting(raw: Any, name: str) -> str:
    row = raw.execute(f"SHOW {name}").fetchone()
    return "" if row is None else str(row[0])


# ---------------------------------------------------------------------- SQLite
class SqliteDriver:
    """One SQLite file (WAL journal, ``synchronous=FULL``, foreign keys on)."""

    kind = "sqlite"
    #: replaces an image's pre-annotation
    UPSERT_SUGGESTION = (
        "INSERT OR REPLACE INTO suggestions (image_id, suggestion, created_at) VALUES (?, ?, ?)"
    )

    def __init__(self, path: Path, *, create: bool) -> None:
        self.path = path
        self.where = str(path)
        if not create and not path.is_file():
            raise InputError(f"{path}: no annotation store (run dad3d annotate init)")
        if not create and path.stat().st_size == 0:
            raise InputError(
                f"{path}: the annotation store is empty (0 bytes): it lost its data; "
                "restore it from a copy"
            )
        #: a store (or its folder) this process may not write is opened read-only
        self.read_only = not create and not (
            os.access(path, os.W_OK) and os.access(path.parent, os.W_OK)
        )

    def connect(self) -> sqlite3.Connection:
        # used by one thread only; close() may run in another, hence no same-thread check
        target = self.path.resolve().as_uri() + "?mode=ro&immutable=1"
        conn = sqlite3.connect(
            target if self.read_only else str(self.path),
            isolation_level=None,
            timeout=BUSY_TIMEOUT_MS / 1000,
            check_same_thread=False,
            uri=self.read_only,
        )
        conn.row_factory = sqlite3.Row
        try:
            if not self.read_only:
                conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA foreign_keys=ON")
            conn.execute("PRAGMA synchronous=FULL")
            conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        except sqlite3.DatabaseError as exc:  # not a SQLite file, or a damaged one
            conn.close()
            raise InputError(f"{self.path}: not a readable annotation store ({exc})") from None
        return conn

    def usable(self, conn: Any) -> bool:
        return True

    def setup(self, conn: sqlite3.Connection, *, create: bool, project_id: str | None) -> None:
        """The tables (made if missing), then an integrity check."""
        try:
            if not self.read_only:
                conn.executescript("BEGIN IMMEDIATE;" + SCHEMA + "COMMIT;")
            check = conn.execute("PRAGMA quick_check").fetchone()
            if check is None or check[0] != "ok":
                raise sqlite3.DatabaseError(f"integrity check: {check[0] if check else 'none'}")
        except sqlite3.DatabaseError as exc:
            raise InputError(f"{self.path}: not a readable annotation store ({exc})") from None

    def begin(self, conn: Any) -> None:
        conn.execute("BEGIN IMMEDIATE")

    def lock_image(self, conn: Any, image_id: int) -> None:
        """Nothing: ``BEGIN IMMEDIATE`` holds the file's write lock already."""

    def lock_images(self, conn: Any) -> None:
        """Nothing: ``BEGIN IMMEDIATE`` holds the file's write lock already."""

    def insert_id(self, conn: Any, sql: str, params: tuple[Any, ...]) -> int:
        return int(conn.execute(sql, params).lastrowid or 0)


# ---------------------------------------------------------------------- PostgreSQL
class _PgConnection:
    """A psycopg connection that takes the store's ``?`` placeholders, reconnects when the
    server went away between two units of work, and names the URL (never the password)
    when it is gone during one."""

    def __init__(self, driver: PostgresDriver) -> None:
        self.driver = driver
        self.raw: Any = driver.open_raw()

    def execute(self, sql: str, params: tuple[Any, ...] | list[Any] | None = None) -> Any:
        import psycopg

        query = sql.replace("?", "%s") if params is not None else sql
        for attempt in (0, 1):
            if self.raw.closed or self.raw.broken:
                self.raw = self.driver.open_raw()
            idle = self.raw.info.transaction_status == psycopg.pq.TransactionStatus.IDLE
            try:
                return self.raw.execute(query, params)
            except (psycopg.OperationalError, psycopg.InterfaceError) as exc:
                # outside a transaction (a read, or BEGIN) nothing was done on the lost
                # connection: once more on a new one. Inside one, the transaction is lost
                # (a client retries with its client_id, which applies once).
                if attempt == 0 and idle and self.raw.broken:
                    log.warning(
                        "%s: connection lost (%s); reconnecting",
                        self.driver.where,
                        _one_line(exc, self.driver.secret),
                    )
                    continue
                raise StoreUnavailableError(
                    f"{self.driver.where}: the database is unavailable "
                    f"({_one_line(exc, self.driver.secret)})"
                ) from None
        raise AssertionError("unreachable")

    def close(self) -> None:
        self.raw.close()


class PostgresDriver:
    """A PostgreSQL database (psycopg 3), one per project.

    Args:
        url: ``postgresql://[user[:password]@][host][:port]/dbname[?param=...]``; the
            password may instead come from ``PGPASSWORD``, ``~/.pgpass`` or a libpq
            service file (libpq reads them).
        create: make the store's tables in an empty database (or check those there).
        project_id: the project's id (``project.json``'s ``store_id``): a database holding
            another project's store is refused, unless that store is empty.
    """

    kind = "postgresql"
    UPSERT_SUGGESTION = (
        "INSERT INTO suggestions (image_id, suggestion, created_at) VALUES (?, ?, ?)"
        " ON CONFLICT (image_id) DO UPDATE SET suggestion = excluded.suggestion,"
        " created_at = excluded.created_at"
    )

    def __init__(self, url: str, *, create: bool, project_id: str | None = None) -> None:
        from ..extras import require

        self.url = url
        self.where = redact(url)
        self.secret = _password(url)
        self.read_only = False
        self.path: Path | None = None
        self._warned = False
        #: set once the store is open: a connection failing after that is the database
        #: going away (:class:`StoreUnavailableError`), not bad input
        self.serving = False
        require("annotate", f"a PostgreSQL store ({self.where})")

    def open_raw(self) -> Any:
        """A new connection (autocommit: the store begins its transactions itself)."""
        import psycopg

        try:
            raw = psycopg.connect(
                self.url,
                autocommit=True,
                connect_timeout=CONNECT_TIMEOUT_S,
                application_name="dad3d annotate",
            )
        except psycopg.Error as exc:
            why = _one_line(exc, self.secret)
            if self.serving:
                raise StoreUnavailableError(
                    f"{self.where}: the database is unavailable ({why})"
                ) from None
            raise InputError(f"{self.where}: cannot connect to the database ({why})") from None
        try:
            # an acknowledged edit is flushed to the server's disk first: never 'off'
            if _setting(raw, "synchronous_commit") == "off":
                raw.execute("SET synchronous_commit = on")
            raw.execute(f"SET lock_timeout = {BUSY_TIMEOUT_MS}")
            if not self._warned and _setting(raw, "fsync") != "on":
                self._warned = True
                log.warning(
                    "%s: the server runs with fsync off: a crash of its machine may lose "
                    "acknowledged edits",
                    self.where,
                )
        except psycopg.Error as exc:
            raw.close()
            raise InputError(f"{self.where}: {_one_line(exc, self.secret)}") from None
        return raw

    def connect(self) -> _PgConnection:
        return _PgConnection(self)

    def usable(self, conn: _PgConnection) -> bool:
        return not conn.raw.closed

    def setup(self, conn: _PgConnection, *, create: bool, project_id: str | None) -> None:
        """Check the store in the database (its schema version, its project); with
        ``create``, make it in a database that has none (one transaction)."""
        import psycopg

        try:
            if create:
                conn.execute("BEGIN")
                try:
                    # one init at a time per database
                    conn.execute("SELECT pg_advisory_xact_lock(?)", (0x0DAD3D,))
                    self._create(conn, project_id)
                except BaseException:
                    conn.execute("ROLLBACK")
                    raise
                conn.execute("COMMIT")
            self._check(conn, project_id)
        except psycopg.Error as exc:
            raise InputError(
                f"{self.where}: not a usable annotation store ({_one_line(exc, self.secret)})"
            ) from None

    def _meta(self, conn: _PgConnection) -> dict[str, str] | None:
        found = conn.execute("SELECT to_regclass('dad3d_store') IS NOT NULL").fetchone()[0]
        if not found:
            return None
        return {k: v for k, v in conn.execute("SELECT key, value FROM dad3d_store").fetchall()}

    def _create(self, conn: _PgConnection, project_id: str | None) -> None:
        meta = self._meta(conn)
        if meta is None:
            present = [
                t
                for t in TABLES
                if conn.execute("SELECT to_regclass(?) IS NOT NULL", (t,)).fetchone()[0]
            ]
            if present:
                raise InputError(
                    f"{self.where}: the database has tables that are not a dad3d annotation "
                    f"store ({', '.join(present)}); give the project an empty database"
                )
            conn.execute(PG_SCHEMA)
            conn.execute(
                "INSERT INTO dad3d_store (key, value) VALUES ('schema_version', ?),"
                " ('project_id', ?)",
                (str(STORE_SCHEMA_VERSION), project_id or ""),
            )
            return
        self._check_version(meta)
        if project_id and meta.get("project_id") != project_id:
            if conn.execute("SELECT EXISTS (SELECT 1 FROM images)").fetchone()[0]:
                raise InputError(
                    f"{self.where}: the database holds another project's annotations; "
                    "give each project its own database"
                )
            # an empty store left by an init that failed after making it: this project's now
            conn.execute("UPDATE dad3d_store SET value = ? WHERE key = 'project_id'", (project_id,))

    def _check_version(self, meta: dict[str, str]) -> None:
        if meta.get("schema_version") != str(STORE_SCHEMA_VERSION):
            raise InputError(
                f"{self.where}: the annotation store there has schema version "
                f"{meta.get('schema_version')!r}; this dad3d reads version "
                f"{STORE_SCHEMA_VERSION}"
            )

    def _check(self, conn: _PgConnection, project_id: str | None) -> None:
        meta = self._meta(conn)
        if meta is None:
            raise InputError(
                f"{self.where}: no annotation store in this database (run dad3d annotate "
                "init PROJECT --database URL)"
            )
        self._check_version(meta)
        if project_id and meta.get("project_id") != project_id:
            raise InputError(
                f"{self.where}: the database holds another project's annotations (not "
                "this project's store_id); give each project its own database"
            )

    def begin(self, conn: _PgConnection) -> None:
        conn.execute("BEGIN")

    def lock_image(self, conn: _PgConnection, image_id: int) -> None:
        """Serialise the writers of one image: the version read next is the one this
        transaction replaces (READ COMMITTED reads what committed before the lock)."""
        conn.execute("SELECT id FROM images WHERE id = ? FOR NO KEY UPDATE", (image_id,))

    def lock_images(self, conn: _PgConnection) -> None:
        """One writer of ``images`` at a time (its content check and insert together);
        reads and edits go on."""
        conn.execute("LOCK TABLE images IN SHARE ROW EXCLUSIVE MODE")

    def insert_id(self, conn: _PgConnection, sql: str, params: tuple[Any, ...]) -> int:
        return int(conn.execute(sql + " RETURNING id", params).fetchone()[0])
