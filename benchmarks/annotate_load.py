"""A bounded load test of the annotation server: concurrent annotators over HTTP, no lost or
duplicated edit; optionally with a crash in the middle.

    python benchmarks/annotate_load.py [--clients 16] [--edits 50] [--images 4]
        [--database postgresql://USER@HOST/EMPTYDB | --database temp]
        [--crash server | --crash postgres]

A throw-away project (``--images`` generated photos, no pre-annotation) is served by
uvicorn on a free loopback port in this process, its store in SQLite or, with
``--database URL``, in that (empty) PostgreSQL database; ``--database temp`` starts a
throw-away PostgreSQL cluster on a Unix socket as the tests do
(``tests/annotate/postgres.py``).

``--crash server`` serves from a ``dad3d annotate serve`` process instead and kills it
with SIGKILL once a third of the edits are acknowledged, then starts it again;
``--crash postgres`` (with ``--database temp``) kills the PostgreSQL server (its
postmaster and every backend, SIGKILL) instead, then restarts it, the annotation server
staying up. Clients retry an edit whose answer did not come (no connection, a 5xx) with
the same ``client_id``, so an edit that was committed but not answered is replayed, not
applied twice. Besides the counts, a crash run prints the requests in flight at the
kill, how long no edit was acknowledged, and how many retries were answered as replays.

Each client (its own HTTP connection, its own thread) makes ``--edits`` pin edits on
image ``client % images + 1``, so clients share images: each edit is ``PUT
/api/images/{id}/pins`` with 10 to 16 pins of a known head, jittered, and a unique
``client_id``; a 409 (another client's edit landed first) is retried on the version the
409 names. Afterwards every image's history must hold each client id exactly once, every
acknowledged edit among them, and versions without gaps. Prints the counts, the retries,
and p50 / p95 latency of the accepted requests and of whole edits (first attempt to
acknowledgement, retries included), and the load average. Loopback only.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

W, H = 320, 240
#: how long a client retries one unanswered edit before it gives up (s)
RETRY_FOR_S = 120.0


@dataclass
class LoadResult:
    """What the clients saw and what the store holds afterwards."""

    acknowledged: list[str] = field(default_factory=list)
    request_s: list[float] = field(default_factory=list)
    edit_s: list[float] = field(default_factory=list)
    conflicts: int = 0
    errors: list[str] = field(default_factory=list)
    stored: Counter[str] = field(default_factory=Counter)
    gaps: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    #: retry edits whose answer did not come (no connection, 5xx) with the same client_id
    retry: bool = False
    #: answers lost (connection errors, 5xx) that were retried
    unanswered: int = 0
    #: retries answered "replayed": committed before, but the first answer was lost
    replayed: int = 0
    #: requests sent and not yet answered, now
    in_flight: int = 0
    #: (time, count) of each acknowledgement, for the outage
    ack_times: list[float] = field(default_factory=list)

    @property
    def lost(self) -> list[str]:
        return [c for c in self.acknowledged if self.stored[c] == 0]

    @property
    def duplicated(self) -> list[str]:
        return [c for c, n in self.stored.items() if n > 1]

    def ok(self, expected: int) -> bool:
        return (
            not self.errors
            and not self.lost
            and not self.duplicated
            and not self.gaps
            and len(self.acknowledged) == expected == sum(self.stored.values())
        )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_project(root: Path, images: int, database: str | None = None) -> Path:
    """A project of ``images`` distinct random photos, without pre-annotation (its store
    in ``database``, an empty PostgreSQL database, when given)."""
    from PIL import Image

    from dad3dheads.annotate.project import init_project

    photos = root / "photos"
    photos.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(images):
        Image.fromarray(rng.integers(0, 255, (H, W, 3), dtype=np.uint8)).save(photos / f"{i}.png")
    init_project(root / "proj", photos, suggest=False, database=database)
    return root / "proj"


class ServerThread:
    """uvicorn serving ``app`` on a loopback port in a background thread."""

    def __init__(self, app: Any, port: int) -> None:
        import uvicorn

        config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = f"http://127.0.0.1:{port}"

    def __enter__(self) -> ServerThread:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the server did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


class ServerProcess:
    """``dad3d annotate serve PROJECT`` in a child process (killable), on a loopback port.
    Its output goes to a file (a pipe nobody reads would fill up with the log lines of an
    outage and stop the server), shown if it fails to start."""

    def __init__(self, project: Path, port: int, options: tuple[str, ...] = ()) -> None:
        self.project, self.port, self.options = project, port, options
        self.url = f"http://127.0.0.1:{port}"
        self.proc: subprocess.Popen[bytes] | None = None
        self.output = tempfile.TemporaryFile()  # noqa: SIM115 (closed by __exit__)

    def start(self, timeout: float = 120) -> ServerProcess:
        import httpx

        cmd = [sys.executable, "-m", "dad3dheads.cli.main", "annotate", "serve"]
        cmd += [str(self.project), "--port", str(self.port), *self.options]
        self.proc = subprocess.Popen(cmd, stdout=self.output, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the server exited: {self.tail()}")
            try:
                if httpx.get(f"{self.url}/api/info", timeout=2).status_code == 200:
                    return self
            except httpx.TransportError:
                time.sleep(0.2)
        self.kill()
        raise RuntimeError(f"the server did not answer in {timeout:.0f} s: {self.tail()}")

    def tail(self, size: int = 4000) -> str:
        """The end of what the server printed (every run so far)."""
        self.output.seek(0)
        return self.output.read().decode(errors="replace")[-size:]

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL, then reap."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)
        self.proc = None

    def __enter__(self) -> ServerProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.kill()
        self.output.close()


def _pin_pool() -> list[dict[str, float]]:
    """Pins on face vertices of a frontal head filling a W x H image."""
    from dad3dheads.annotate.head import shared_head

    head = shared_head("open")
    truth = head.fitter.initial(W, H)
    truth.shape[:3] = [0.5, -0.3, 0.2]
    pix, _ = truth.project(head.fitter.mesh(truth))
    face = np.asarray(head.assets.vertex_sets["face"])
    idx = np.random.default_rng(1).choice(face, 40, replace=False)
    return [{"vertex": int(v), "x": float(pix[v, 0]), "y": float(pix[v, 1])} for v in idx]


def _client(url: str, k: int, edits: int, images: int, pool: list, out: LoadResult) -> None:
    import httpx

    rng = np.random.default_rng(100 + k)
    image = k % images + 1
    with httpx.Client(base_url=url, timeout=60, headers={"X-Annotator": f"client{k}"}) as c:
        version = c.get(f"/api/images/{image}").json()["version"]
        for i in range(edits):
            cid = f"c{k}-e{i}"
            chosen = rng.choice(len(pool), int(rng.integers(10, 17)), replace=False)
            pins = [
                {
                    **pool[j],
                    "x": pool[j]["x"] + rng.normal(0, 1),
                    "y": pool[j]["y"] + rng.normal(0, 1),
                }
                for j in chosen
            ]
            start = time.perf_counter()
            retried = False
            while True:
                t = time.perf_counter()
                body = {"pins": pins, "base_version": version, "client_id": cid}
                with out.lock:
                    out.in_flight += 1
                try:
                    r: Any = c.put(f"/api/images/{image}/pins", json=body)
                except httpx.TransportError as exc:
                    r = exc
                finally:
                    with out.lock:
                        out.in_flight -= 1
                if isinstance(r, Exception) or r.status_code >= 500:
                    if not out.retry:
                        what = r if isinstance(r, Exception) else f"{r.status_code} {r.text[:200]}"
                        out.errors.append(f"{cid}: {what}")
                        return
                    with out.lock:
                        out.unanswered += 1
                    if time.perf_counter() - start > RETRY_FOR_S:
                        out.errors.append(f"{cid}: no answer in {RETRY_FOR_S:.0f} s of retries")
                        return
                    retried = True
                    time.sleep(0.05)  # the server or its database is down: the same edit again
                    continue
                if r.status_code == 409:
                    version = r.json()["version"]
                    with out.lock:
                        out.conflicts += 1
                    continue
                if r.status_code != 200:
                    out.errors.append(f"{cid}: {r.status_code} {r.text[:200]}")
                    return
                answer = r.json()
                version = answer["version"]
                now = time.perf_counter()
                with out.lock:
                    out.replayed += bool(retried and answer.get("replayed"))
                    out.request_s.append(now - t)
                    out.edit_s.append(now - start)
                    out.acknowledged.append(cid)
                    out.ack_times.append(now)
                break


def run_load(
    url: str,
    clients: int,
    edits: int,
    images: int,
    retry: bool = False,
    during: Any = None,
) -> LoadResult:
    """Run the clients against the server at ``url``, then read back every history.

    Args:
        retry: retry an edit whose answer did not come (:class:`LoadResult`).
        during: called with the live result in this thread while the clients run (a crash,
            :func:`crash_when`); the clients are waited for afterwards.
    """
    import httpx

    out = LoadResult(retry=retry)
    pool = _pin_pool()
    threads = [
        threading.Thread(target=_client, args=(url, k, edits, images, pool, out), daemon=True)
        for k in range(clients)
    ]
    for t in threads:
        t.start()
    try:
        if during is not None:
            during(out)
    finally:
        deadline = time.monotonic() + 600
        for t in threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
    if any(t.is_alive() for t in threads):
        out.errors.append("a client did not finish in 600 s")
    with httpx.Client(base_url=url, timeout=60) as c:
        for image in range(1, images + 1):
            hist = c.get(f"/api/images/{image}/history").json()
            versions = [h["version"] for h in hist]
            if versions != list(range(len(versions))):
                out.gaps.append(f"image {image}: versions {versions[:5]}...")
            out.stored.update(h["client_id"] for h in hist if h["client_id"])
    return out


@dataclass
class Crash:
    """What a crash run saw (:func:`crash_when`)."""

    in_flight: int = 0
    acknowledged_before: int = 0
    down_s: float = 0.0
    #: when the kill was (``time.perf_counter()``)
    at: float = 0.0

    def outage_s(self, res: LoadResult) -> float:
        """The longest time without an acknowledgement from the kill on (answers already
        on their way at the kill arrive just after it: the gap is the outage)."""
        times = sorted(res.ack_times)
        gaps = [b - a for a, b in itertools.pairwise(times) if b > self.at]
        return max(gaps) if gaps else float("nan")


def crash_when(fraction_of: int, kill: Any, restart: Any, crash: Crash, wait_s: float = 0.0) -> Any:
    """A ``during`` for :func:`run_load`: once ``fraction_of`` edits are acknowledged,
    ``kill()``, record what was in flight, wait ``wait_s``, ``restart()``."""

    def during(out: LoadResult) -> None:
        deadline = time.monotonic() + 600
        while len(out.acknowledged) < fraction_of:
            if out.errors or time.monotonic() > deadline:
                return
            time.sleep(0.01)
        with out.lock:
            crash.in_flight = out.in_flight
            crash.acknowledged_before = len(out.acknowledged)
        crash.at = time.perf_counter()
        kill()
        time.sleep(wait_s)
        restart()
        crash.down_s = time.perf_counter() - crash.at

    return during


def percentile_ms(values: list[float], q: float) -> float:
    return float(np.percentile(values, q) * 1000) if values else float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clients", type=int, default=16, help="concurrent clients (default 16)")
    p.add_argument("--edits", type=int, default=50, help="edits per client (default 50)")
    p.add_argument("--images", type=int, default=4, help="images the clients share (default 4)")
    p.add_argument(
        "--database",
        metavar="URL",
        help="an empty PostgreSQL database for the store (postgresql://USER@HOST/DB), or "
        "'temp' for a throw-away cluster (default: SQLite)",
    )
    p.add_argument(
        "--crash",
        choices=("server", "postgres"),
        help="SIGKILL the annotation server (server) or the PostgreSQL server (postgres, "
        "with --database temp) once a third of the edits are acknowledged, then restart it",
    )
    args = p.parse_args(argv)
    if args.crash == "postgres" and args.database != "temp":
        p.error("--crash postgres needs --database temp (a cluster this run may kill)")
    from dad3dheads.annotate.database import redact

    cluster = _temp_cluster() if args.database == "temp" else None
    database = cluster.new_database() if cluster is not None else args.database
    crash = Crash()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            project = make_project(Path(tmp), args.images, database)
            t = time.perf_counter()
            res = _run(args, project, cluster, crash)
            wall = time.perf_counter() - t
    finally:
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.stop()
            import shutil

            shutil.rmtree(cluster.root, ignore_errors=True)
    expected = args.clients * args.edits
    where = "SQLite" if database is None else f"PostgreSQL {redact(database)}"
    print(f"store: {where}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(
        f"{args.clients} clients x {args.edits} edits on {args.images} images: "
        f"{len(res.acknowledged)}/{expected} acknowledged, {sum(res.stored.values())} stored, "
        f"{len(res.lost)} lost, {len(res.duplicated)} duplicated, {res.conflicts} 409 retries, "
        f"{len(res.errors)} errors, in {wall:.1f} s"
    )
    print(
        f"request latency p50 {percentile_ms(res.request_s, 50):.0f} ms, "
        f"p95 {percentile_ms(res.request_s, 95):.0f} ms; edit (with retries) p50 "
        f"{percentile_ms(res.edit_s, 50):.0f} ms, p95 {percentile_ms(res.edit_s, 95):.0f} ms"
    )
    if args.crash is not None:
        print(
            f"crash ({args.crash}, SIGKILL) after {crash.acknowledged_before} acknowledged "
            f"edits with {crash.in_flight} request(s) in flight; restarted in "
            f"{crash.down_s:.1f} s; no edit acknowledged for "
            f"{crash.outage_s(res):.1f} s; {res.unanswered} retries of unanswered "
            f"requests (every 50 ms), {res.replayed} edit(s) answered as replays"
        )
    for e in res.errors[:5] + res.gaps[:5]:
        print(e)
    return 0 if res.ok(expected) else 1


def _temp_cluster() -> Any:
    """A throw-away PostgreSQL cluster, as the tests start one."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "tests" / "annotate" / "postgres.py"
    spec = importlib.util.spec_from_file_location("dad3d_test_postgres", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.start_cluster()


def _run(args: argparse.Namespace, project: Path, cluster: Any, crash: Crash) -> LoadResult:
    n = args.clients * args.edits
    if args.crash is None:
        from dad3dheads.annotate.server import create_app

        with ServerThread(create_app(project), free_port()) as thread:
            return run_load(thread.url, args.clients, args.edits, args.images)
    with ServerProcess(project, free_port()) as server:
        if args.crash == "server":
            during = crash_when(n // 3, server.kill, server.start, crash)
        else:
            during = crash_when(n // 3, cluster.kill9, cluster.start, crash)
        return run_load(server.url, args.clients, args.edits, args.images, True, during)


if __name__ == "__main__":
    raise SystemExit(main())
