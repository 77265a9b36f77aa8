"""A throw-away PostgreSQL cluster for the tests: ``initdb`` into a temporary folder, the
server (``postgres -D``, a child of this process, so that a killed postmaster is reaped
and its PID free for the restart) listening on a Unix socket in that folder only (no
TCP), stopped and removed at the end of the session.

PostgreSQL refuses to run as root: when the tests run as root (CI), the cluster's folder
belongs to the ``postgres`` user (Debian's package makes it; else ``nobody``) and its
commands run through ``runuser``. Without PostgreSQL's server binaries (``initdb``,
``pg_ctl``: on PATH or under ``/usr/lib/postgresql/*/bin``) the tests that need it skip,
saying so; with ``DAD3D_REQUIRE_POSTGRES=1`` (``.ci/run`` sets it) they fail instead, so
CI cannot pass without running them.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import pytest

#: the cluster's superuser (trusted on the socket) and a user who needs a password
SUPERUSER = "dad3d"
PASSWORD_USER, PASSWORD = "alice", "s3cret-Pa55word"


def find_bindir() -> Path | None:
    """The folder of ``initdb`` and ``pg_ctl``, or None."""
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(os.path.realpath(found)).parent
    candidates = sorted(
        glob.glob("/usr/lib/postgresql/*/bin/initdb"),
        key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0,
    )
    return Path(candidates[-1]).parent if candidates else None


class Cluster:
    """One running PostgreSQL server on a Unix socket in ``root``."""

    def __init__(self, bindir: Path, root: Path, user: str | None) -> None:
        self.bindir, self.root, self.user = bindir, root, user
        self.data = root / "data"
        self.log = root / "server.log"
        self.proc: subprocess.Popen[bytes] | None = None

    # ------------------------------------------------------------------ commands
    def _run(self, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        cmd = [str(self.bindir / args[0]), *args[1:]]
        if self.user is not None:
            cmd = ["runuser", "-u", self.user, "--", *cmd]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if done.returncode != 0:
            log = self.log.read_text()[-3000:] if self.log.exists() else ""
            raise RuntimeError(f"{' '.join(cmd)}: {done.stdout}{done.stderr}\n{log}")
        return done

    def init(self) -> None:
        self._run(
            "initdb", "-D", str(self.data), "-U", SUPERUSER, "-E", "UTF8", "--no-instructions",
            "--auth-local=trust", "--auth-host=reject",
        )  # fmt: skip
        with (self.data / "postgresql.conf").open("a") as f:
            f.write(
                "\nlisten_addresses = ''\n"
                f"unix_socket_directories = '{self.root}'\n"
                "max_connections = 200\n"
                "fsync = on\nsynchronous_commit = on\n"
            )
        (self.data / "pg_hba.conf").write_text(
            f"local all {PASSWORD_USER} scram-sha-256\nlocal all all trust\n"
        )

    def start(self, timeout: float = 120) -> None:
        """Start the server (crash recovery first after :meth:`kill9`); return once it
        accepts connections."""
        import psycopg

        cmd = [str(self.bindir / "postgres"), "-D", str(self.data)]
        if self.user is not None:
            cmd = ["runuser", "-u", self.user, "--", *cmd]
        with self.log.open("ab") as log:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=log,
                start_new_session=True,
                preexec_fn=_die_with_parent,
            )
        deadline = time.monotonic() + timeout
        while True:
            try:
                psycopg.connect(self.url("postgres"), connect_timeout=5).close()
                return
            except psycopg.OperationalError as exc:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    tail = self.log.read_text(errors="replace")[-3000:]
                    raise RuntimeError(f"PostgreSQL did not start ({exc}):\n{tail}") from None
                time.sleep(0.1)

    def stop(self) -> None:
        """Stop the server (SIGQUIT: an immediate shutdown) and wait for it."""
        if self.proc is None:
            return
        with contextlib.suppress(OSError, ValueError):
            os.kill(self.postmaster_pid(), signal.SIGQUIT)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=30)
        self.proc = None

    # ------------------------------------------------------------------ crash
    def postmaster_pid(self) -> int:
        return int((self.data / "postmaster.pid").read_text().split()[0])

    def kill9(self) -> list[int]:
        """SIGKILL the postmaster and, at once, every process of the server (its backends,
        its writers): a crash of PostgreSQL. Returns when all are gone."""
        pm = self.postmaster_pid()
        pids = [pm, *_children(pm)]
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if self.proc is not None:  # the postmaster (or runuser, its parent) reaped
            self.proc.wait(timeout=60)
            self.proc = None
        deadline = time.monotonic() + 60
        while any(_alive(p) for p in pids):
            if time.monotonic() > deadline:
                raise RuntimeError(f"PostgreSQL processes still alive after SIGKILL: {pids}")
            time.sleep(0.05)
        return pids

    # ------------------------------------------------------------------ databases
    def url(self, dbname: str, user: str = SUPERUSER, password: str | None = None) -> str:
        auth = user if password is None else f"{user}:{password}"
        return f"postgresql://{auth}@/{dbname}?host={self.root}"

    def admin(self, sql: str) -> None:
        import psycopg

        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            conn.execute(sql)

    def create_database(self, owner: str = SUPERUSER) -> str:
        """A new empty database (owned by ``owner``); its name."""
        name = f"t_{uuid.uuid4().hex[:12]}"
        self.admin(f'CREATE DATABASE "{name}" OWNER "{owner}"')
        return name

    def new_database(self) -> str:
        """A new empty database's URL (the superuser's, no password)."""
        return self.url(self.create_database())


def _die_with_parent() -> None:
    """In the child: SIGTERM when this test process dies (a pytest killed by a timeout
    leaves no server running; runuser passes it on to the postmaster)."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _children(pid: int) -> list[int]:
    out = []
    for stat in glob.glob("/proc/[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            fields = Path(stat).read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                out.append(int(Path(stat).parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _unavailable(why: str) -> None:
    if os.environ.get("DAD3D_REQUIRE_POSTGRES") == "1":
        pytest.fail(f"DAD3D_REQUIRE_POSTGRES=1 but {why}")
    pytest.skip(why)


def start_cluster() -> Cluster:
    """A started cluster in a new temporary folder (the caller stops it)."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        _unavailable("psycopg is not installed (pip install 'dad3dheads[annotate]')")
    bindir = find_bindir()
    if bindir is None:
        _unavailable(
            "no PostgreSQL server binaries (initdb, pg_ctl) on PATH or in "
            "/usr/lib/postgresql/*/bin: apt-get install postgresql"
        )
    assert bindir is not None
    user = None
    # short: the socket's path must fit in 107 bytes
    root = Path(tempfile.mkdtemp(prefix="dad3d-pg-", dir="/tmp"))
    if os.geteuid() == 0:  # postgres will not run as root
        user = next((u for u in ("postgres", "nobody") if _has_user(u)), None)
        if user is None or not shutil.which("runuser"):
            shutil.rmtree(root, ignore_errors=True)
            _unavailable("running as root without a 'postgres' user or runuser")
        assert user is not None
        entry = pwd.getpwnam(user)
        os.chown(root, entry.pw_uid, entry.pw_gid)
    os.chmod(root, 0o755)
    cluster = Cluster(bindir, root, user)
    try:
        cluster.init()
        cluster.start()
        cluster.admin(f"CREATE ROLE {PASSWORD_USER} LOGIN PASSWORD '{PASSWORD}'")
    except BaseException:
        with contextlib.suppress(Exception):
            cluster.stop()
        shutil.rmtree(root, ignore_errors=True)
        raise
    return cluster


def _has_user(name: str) -> bool:
    try:
        pwd.getpwnam(name)
    except KeyError:
        return False
    return True


@pytest.fixture(scope="session")
def pg_cluster():
    """The session's PostgreSQL server (skips without one: module docstring)."""
    cluster = start_cluster()
    try:
        yield cluster
    finally:
        with contextlib.suppress(Exception):
            cluster.stop()
        shutil.rmtree(cluster.root, ignore_errors=True)


@pytest.fixture
def pg_url(pg_cluster) -> str:
    """A new empty database on the session's server."""
    return pg_cluster.new_database()
