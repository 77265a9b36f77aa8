"""Inference speed of ``dad3d predict`` on the CPU, torch and onnxruntime side by side, one run.

Usage: python benchmarks/predict_speed.py [--checkpoint CKPT] [--onnx FILE] [--images 32]
                                         [--repeats 5] [--threads N] [--peer-python PY]
                                         [--busy]

Uses the shipped default model unless ``--checkpoint`` is given (its ONNX export from
``--onnx``, else the cache's, exported on first use), on copies of matplotlib's
``grace_hopper.jpg`` (one face, 512 x 600). Everything is measured in this one run, on
this machine, after a warm-up, in ``--repeats`` interleaved rounds (every measurement
once per round, so that load from other processes falls on all of them alike); each
figure is the best round, the median round beside it:

* the network and head layer alone (what the ONNX graph computes), ms per face at batch 1
  and at batch ``--images``, calls of one batch back to back (64 faces a round): torch
  (``HeadRegressor.run``) and onnxruntime
  (:class:`~dad3dheads.inference.onnx_backend.OnnxNetwork`), for the default model and
  ``--fast``'s own (``--fast-checkpoint``);
* detection alone (RetinaFace, onnxruntime, one thread), ms per photo: at full size, at
  the default's 512 px (:data:`~dad3dheads.inference.detector.DEFAULT_DETECT_SIZE`) and at
  the fast path's size (:data:`~dad3dheads.inference.predictor.FAST_DETECT_SIZE`);
* the whole pipeline (detect, crop, network, head layer, test-time views, mapping back;
  no file writing), for each inference setting: ms per one-face photo with one image per
  call, and images/s with ``--images`` images per ``predict_many`` call (crops batched);
  the settings are predict's default (``Predictor(model)`` as it is: the mirror, ONNX,
  one thread, detection at 512 px), the same with ``--backend torch``, the default before
  issue 37 (torch on torch's own threads, detection at full size), one pass, mirror +
  four shifts (``--shift 2``), the fast settings on the default model, and ``--fast``.

With ``--busy`` every round is taken twice, quiet and busy: for the busy half a neighbour
process (a tight Python loop, started for that half and killed after it; it ends by
itself after ``--busy-limit`` seconds or when this script is gone) keeps one core busy.
Each figure then has a quiet and a busy column and the ratio of their medians.

With ``--peer-python PY`` (a Python with ``mediapipe`` 0.10.x, in a virtual environment of
its own: ``python3.11 -m venv mp && mp/bin/pip install mediapipe==0.10.14``; its wheel
carries its models), MediaPipe's face mesh on the same photo joins the same rounds, run
by ``benchmarks/_peer_mediapipe.py`` in a child process: per photo in static-image mode
(face detection and the 468-point mesh each call) and per frame in video mode (tracked).
3DDFA_V2 is not on PyPI, so it cannot be installed here.

The load average before and after is printed: on a shared machine a figure taken under
load is not one to quote (torch's threads suffer most: a two-thread barrier waits for a
descheduled thread at every layer).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

TTA_SHIFT = 2.0  # crop pixels: the shifted views of the flip + shifts mode
NETWORK_FACES = 64  # faces per round of a network-only timing (calls of one batch in a row)


#: the neighbour of ``--busy``: one core kept busy until ``argv[1]`` seconds have passed
#: or its parent (this script) is gone
_SPIN = (
    "import os, sys, time\n"
    "end, parent = time.monotonic() + float(sys.argv[1]), os.getppid()\n"
    "while time.monotonic() < end and os.getppid() == parent:\n"
    "    pass\n"
)


class _Neighbour:
    """Another process that keeps one core busy during the busy half of each round: a
    tight loop, started for that half and killed after it; it ends by itself after
    ``limit`` seconds or when this script is gone, so it can never outlive the run."""

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.proc: subprocess.Popen[bytes] | None = None

    def busy(self, on: bool) -> None:
        self.close()
        if on:
            self.proc = subprocess.Popen([sys.executable, "-c", _SPIN, str(self.limit)])
            time.sleep(0.3)  # let it start spinning before the timings

    def close(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is not None:
                raise SystemExit("the --busy neighbour ended early: raise --busy-limit")
            self.proc.kill()
            self.proc.wait(timeout=10)
            self.proc = None


class _Rounds:
    """Timings taken in interleaved rounds: every task once per round, in turn, so that a
    burst of load from another process hits all of them alike rather than one; each task's
    figure is its best round (the cost when nothing interfered; Python's ``timeit`` takes
    the minimum for the same reason) and its median round. With a neighbour each round is
    run quiet (neighbour paused) and then busy (neighbour spinning on a core)."""

    def __init__(self) -> None:
        self.tasks: dict[str, tuple[Callable[[], Any], int]] = {}
        self.times: dict[str, dict[str, list[float]]] = {"quiet": {}, "busy": {}}

    def add(self, name: str, fn: Callable[[], Any], items: int = 1) -> None:
        """Time ``fn``, which handles ``items`` faces or photos."""
        self.tasks[name] = (fn, items)
        for phase in self.times.values():
            phase[name] = []

    def run(self, rounds: int, neighbour: _Neighbour | None = None) -> None:
        for name, (fn, _) in self.tasks.items():  # warm-up: sessions, first calls
            fn()
            _say(f"warmed up {name}")
        phases = ("quiet", "busy") if neighbour is not None else ("quiet",)
        for r in range(rounds):
            for phase in phases:
                if neighbour is not None:
                    neighbour.busy(phase == "busy")
                for name, (fn, _) in self.tasks.items():
                    t = time.perf_counter()
                    fn()
                    self.times[phase][name].append(time.perf_counter() - t)
                _say(f"round {r + 1} of {rounds}, {phase}")
        if neighbour is not None:
            neighbour.busy(False)

    def per_item(self, name: str, phase: str = "quiet") -> tuple[float, float]:
        """(best, median) seconds per item."""
        ts, n = self.times[phase][name], self.tasks[name][1]
        return min(ts) / n, statistics.median(ts) / n


class _Peer:
    """MediaPipe's face mesh in a child process (``benchmarks/_peer_mediapipe.py``)."""

    def __init__(self, python: str) -> None:
        child = Path(__file__).with_name("_peer_mediapipe.py")
        self.proc = subprocess.Popen(
            [python, str(child)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.version = self._read().removeprefix("ready ")

    def _read(self) -> str:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the MediaPipe child {self.proc.args!r} ended; is mediapipe there?")
        return line.strip()

    def run(self, mode: str, count: int) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(f"{mode} {count}\n")
        self.proc.stdin.flush()
        faces = int(self._read().split()[1])
        if faces != 1:
            raise SystemExit(f"MediaPipe found {faces} faces on grace_hopper.jpg, not 1")

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write("quit\n")
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def _cpu() -> str:
    """The CPU's model name (Linux), else the platform's processor string."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def _say(text: str) -> None:
    """Progress on stderr (the tables go to stdout)."""
    print(f"[{time.strftime('%H:%M:%S')}, load {_load()}] {text}", file=sys.stderr, flush=True)


def _on_threads(n: int, fn: Callable[[], Any]) -> Callable[[], Any]:
    """``fn`` run with torch on ``n`` intra-op threads (set just before it)."""

    def run() -> Any:
        torch.set_num_threads(n)
        return fn()

    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint")
    ap.add_argument("--onnx", help="the checkpoint's .onnx export (default: the cache's)")
    ap.add_argument("--images", type=int, default=32, help="batch of crops / images per call")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads of the network-only rows (default 1, as in Predictor)",
    )
    ap.add_argument(
        "--fast-checkpoint", default="fast", help="--fast's own network (none: leave it out)"
    )
    ap.add_argument("--peer-python", help="a Python with mediapipe: its face mesh side by side")
    ap.add_argument(
        "--busy",
        action="store_true",
        help="time every setting quiet and with one core kept busy by a neighbour process",
    )
    ap.add_argument(
        "--busy-limit",
        type=float,
        default=600.0,
        help="seconds after which a --busy neighbour ends by itself (default 600; one is "
        "started per round)",
    )
    args = ap.parse_args()
    own_threads = torch.get_num_threads()  # torch's own setting: the default before issue 37
    torch.set_num_threads(args.threads)
    import matplotlib.cbook as cbook
    import onnxruntime as ort
    from PIL import Image

    from dad3dheads.inference import Predictor
    from dad3dheads.inference.default_model import resolve_checkpoint
    from dad3dheads.inference.detector import (
        DEFAULT_DETECT_SIZE,
        DETECT_MAX_PIXELS,
        detect_reduced,
    )
    from dad3dheads.inference.onnx_backend import OnnxNetwork
    from dad3dheads.inference.predictor import FAST_DETECT_SIZE, FAST_SETTINGS
    from dad3dheads.model.checkpoint import load_model

    load_before = _load()
    image = np.asarray(Image.open(cbook.get_sample_data("grace_hopper.jpg")).convert("RGB"))
    model = load_model(resolve_checkpoint(args.checkpoint))
    network = OnnxNetwork.for_model(model, args.onnx)
    N, R = args.images, args.repeats
    S = int(model.image_size)

    nets = {"": (model, network)}
    if args.fast_checkpoint != "none":
        fast_model = load_model(resolve_checkpoint(args.fast_checkpoint))
        nets[f" ({args.fast_checkpoint}, {fast_model.image_size} px)"] = (
            fast_model,
            OnnxNetwork.for_model(fast_model),
        )

    rounds = _Rounds()
    # the network and head layer alone
    for tag, (net_model, net_onnx) in nets.items():
        side = int(net_model.image_size)
        x = torch.randn(N, 3, side, side) * 0.5
        for b in (1, N):
            # calls back to back, about 64 faces a round: the steady cost of a loop of
            # calls (one call a round measures the caches that the other tasks left cold)
            k = max(1, NETWORK_FACES // b)
            xb = x[:b].contiguous(memory_format=torch.channels_last)
            rounds.add(
                f"torch{tag} {b}",
                lambda xb=xb, m=net_model, k=k: [m.run(xb) for _ in range(k)],
                b * k,
            )
            arr = x[:b].numpy()
            rounds.add(
                f"onnxruntime{tag} {b}",
                lambda arr=arr, o=net_onnx, k=k: [o.run_array(arr) for _ in range(k)],
                b * k,
            )
    # detection alone
    base = Predictor(model, onnx=network.path)
    small = FAST_SETTINGS["detect_max_pixels"]
    detections = {
        "full size (up to 2048 px)": DETECT_MAX_PIXELS,
        f"{DEFAULT_DETECT_SIZE} px (the default)": DEFAULT_DETECT_SIZE**2,
        f"{FAST_DETECT_SIZE} px (--fast)": small,
    }
    for name, pixels in detections.items():
        rounds.add(name, lambda k=pixels: detect_reduced(base.detector, image, k))
    # the whole pipeline, per inference setting
    shifts = {"flip": True, "shift": TTA_SHIFT}
    before = {
        "backend": "torch",
        "torch_threads": own_threads,
        "detect_max_pixels": DETECT_MAX_PIXELS,
    }
    modes: dict[str, dict[str, Any]] = {
        "default (mirror, onnx, 1 thread, detect 512)": {},
        "the default with --backend torch": {"backend": "torch"},
        f"before issue 37 (mirror, torch, {own_threads} threads, full size)": before,
        "one pass (--no-flip)": {"flip": False},
        "mirror + shifts (--shift 2, 10 passes)": shifts,
        "fast settings (one pass, onnx, detect 256)": FAST_SETTINGS,
    }
    owner = dict.fromkeys(modes, nets[""])
    for tag, pair in nets.items():
        if tag:
            modes[f"--fast{tag}"] = FAST_SETTINGS
            owner[f"--fast{tag}"] = pair
    images = [image] * N
    for name, kw in modes.items():
        net_model, net_onnx = owner[name]
        kw = {**kw, **({"onnx": net_onnx.path} if kw.get("backend", "onnx") == "onnx" else {})}
        # torch's threads are the process's (Predictor leaves them alone): each round sets
        # its mode's, one as dad3d predict sets it unless the mode says otherwise
        t = kw.pop("torch_threads", 1)
        p = Predictor(net_model, detector=base.detector, batch_size=N, **kw)
        rounds.add(
            f"{name} one", _on_threads(t, lambda p=p: [p.predict(image) for _ in range(4)]), 4
        )
        rounds.add(f"{name} many", _on_threads(t, lambda p=p: p.predict_many(images)), N)
    peer = _Peer(args.peer_python) if args.peer_python else None
    peers = {
        "MediaPipe face mesh, static image (detection + 468 points)": "image",
        "MediaPipe face mesh, video mode (tracked, per frame)": "video",
    }
    if peer is not None:
        for name, mode in peers.items():
            rounds.add(name, lambda m=mode: peer.run(m, 4), 4)
    neighbour = _Neighbour(args.busy_limit) if args.busy else None
    try:
        with torch.no_grad():
            rounds.run(R, neighbour)
    finally:
        if neighbour is not None:
            neighbour.close()
        if peer is not None:
            peer.close()

    print(
        f"{datetime.date.today()}, {_cpu()}, {os.cpu_count()} cores; torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), onnxruntime {ort.__version__} "
        f"({base.onnx_threads} thread in Predictor); input {S} px; "
        f"grace_hopper.jpg 512 x 600, one face; load average {load_before} before, "
        f"{_load()} after"
    )
    busy = neighbour is not None
    print(
        f"\n(each figure: best of {R} interleaved rounds, the median round in brackets"
        + (
            "; quiet, then busy: another process kept one core busy; busy/quiet: the "
            "ratio of the medians)"
            if busy
            else ")"
        )
    )

    def ms(name: str, phase: str = "quiet") -> str:
        best, median = rounds.per_item(name, phase)
        return f"{1000 * best:.2f} ({1000 * median:.2f})"

    def cells(name: str) -> str:
        """quiet | busy | ratio (with --busy), else quiet alone."""
        if not busy:
            return ms(name)
        ratio = rounds.per_item(name, "busy")[1] / rounds.per_item(name, "quiet")[1]
        return f"{ms(name)} | {ms(name, 'busy')} | {ratio:.2f}"

    def header(first: str, unit: str) -> None:
        cols = [f"{unit}, quiet", f"{unit}, busy", "busy/quiet"] if busy else [unit]
        print(f"\n| {first} | {' | '.join(cols)} |")
        print("|---" * (len(cols) + 1) + "|")

    for b in (1, N):
        header(f"network + head layer, batch {b}", "ms per face")
        for tag in nets:
            for name in (f"torch{tag}", f"onnxruntime{tag}"):
                print(f"| {name} | {cells(f'{name} {b}')} |")
    header("detection only", "ms per photo")
    for name in detections:
        print(f"| {name} | {cells(name)} |")
    header("whole predict, 1 photo per call", "ms per one-face photo")
    for name in modes:
        print(f"| {name} | {cells(f'{name} one')} |")
    header(f"whole predict, {N} photos per call", "ms per photo")
    for name in modes:
        print(f"| {name} | {cells(f'{name} many')} |")
    if peer is not None:
        header(f"peer on the same photo ({peer.version})", "ms per photo")
        for name in peers:
            print(f"| {name} | {cells(name)} |")


if __name__ == "__main__":
    main()
