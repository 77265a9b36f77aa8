"""Durability and concurrency over real HTTP, on both back ends (``backend``): the server
killed with SIGKILL while edits are in flight keeps every acknowledged edit; concurrent
clients lose and duplicate none; on PostgreSQL, a crash of the database server itself
(SIGKILL of its postmaster and backends) and its restart lose nothing acknowledged, and
the annotation server, still running, reconnects."""

from __future__ import annotations

import importlib.util
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from .conftest import known_head, pins_of

REPO = Path(__file__).resolve().parents[2]


def _load_benchmark():
    spec = importlib.util.spec_from_file_location(
        "annotate_load", REPO / "benchmarks" / "annotate_load.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["annotate_load"] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


LOAD = _load_benchmark()


def _check_history(url: str, acked: dict[int, list[tuple[str, int]]]) -> None:
    """Every acknowledged edit stored at its version, each client id once, no gaps."""
    for image, edits in acked.items():
        hist = httpx.get(f"{url}/api/images/{image}/history", timeout=30).json()
        ids = [h["client_id"] for h in hist if h["client_id"]]
        assert len(ids) == len(set(ids)), f"image {image}: a client id applied twice"
        stored = {h["client_id"]: h["version"] for h in hist if h["client_id"]}
        for cid, version in edits:
            assert stored.get(cid) == version, f"acknowledged edit {cid} lost"
        now = httpx.get(f"{url}/api/images/{image}", timeout=30).json()
        assert now["version"] >= edits[-1][1]
        assert [h["version"] for h in hist] == list(range(len(hist)))


def test_sigkill_loses_no_acknowledged_edit(any_project, head):
    server = LOAD.ServerProcess(any_project, LOAD.free_port()).start()
    url = server.url
    acked: dict[int, list[tuple[str, int]]] = {1: [], 2: []}
    failures: list[str] = []
    pins = pins_of(head, known_head(head), count=12)
    stop = threading.Event()

    def writer(image: int) -> None:
        version, i = 0, 0
        headers = {"X-Annotator": f"writer{image}"}
        with httpx.Client(base_url=url, timeout=30, headers=headers) as c:
            while not stop.is_set():
                cid = f"img{image}-{i}"
                body = {"pins": pins[: 6 + i % 6], "base_version": version, "client_id": cid}
                try:
                    r = c.put(f"/api/images/{image}/pins", json=body)
                except httpx.TransportError:
                    return  # the server is gone: this edit was never acknowledged
                if r.status_code != 200:
                    failures.append(f"{cid}: {r.status_code} {r.text[:300]}")
                    return
                version = r.json()["version"]
                acked[image].append((cid, version))
                i += 1

    threads = [threading.Thread(target=writer, args=(k,)) for k in acked]
    try:
        for t in threads:
            t.start()
        deadline = time.monotonic() + 300
        while min(len(v) for v in acked.values()) < 8:
            assert not failures, failures
            assert time.monotonic() < deadline, "the writers did not get 8 edits each in"
            time.sleep(0.05)
        server.kill()  # while both writers have requests in flight
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=60)
        server.kill()
    assert not failures, failures
    with LOAD.ServerProcess(any_project, LOAD.free_port()) as again:
        _check_history(again.url, acked)


def test_a_crash_of_postgresql_loses_no_acknowledged_edit(pg_cluster, tmp_path):
    """SIGKILL of PostgreSQL (postmaster and backends) with 16 clients' edits in flight,
    then a restart (crash recovery from its WAL): the annotation server stays up,
    reconnects, and every acknowledged edit is there; the clients' retries of unanswered
    edits (same client_id) apply once."""
    project = LOAD.make_project(tmp_path, 4, pg_cluster.new_database())
    crash = LOAD.Crash()
    clients, edits = 16, 6
    with LOAD.ServerProcess(project, LOAD.free_port()) as server:
        during = LOAD.crash_when(
            clients * edits // 3, pg_cluster.kill9, pg_cluster.start, crash, wait_s=0.5
        )
        res = LOAD.run_load(server.url, clients, edits, 4, retry=True, during=during)
        assert server.alive(), "the annotation server died with its database"
    assert crash.acknowledged_before >= clients * edits // 3
    assert res.unanswered > 0, "no request met the outage: the crash tested nothing"
    assert not res.errors, res.errors
    assert not res.lost and not res.duplicated and not res.gaps
    assert len(res.acknowledged) == sum(res.stored.values()) == clients * edits


@pytest.mark.parametrize("clients, edits", [(16, 5)])
def test_concurrent_clients_lose_and_duplicate_nothing(any_project, head, clients, edits):
    from dad3dheads.annotate.server import create_app

    with LOAD.ServerThread(create_app(any_project), LOAD.free_port()) as server:
        res = LOAD.run_load(server.url, clients, edits, images=3)
    assert not res.errors, res.errors
    assert not res.lost and not res.duplicated and not res.gaps
    assert len(res.acknowledged) == sum(res.stored.values()) == clients * edits
    assert res.conflicts > 0  # clients shared images: some edits had to be retried
