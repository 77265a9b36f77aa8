"""Inference speed of ``dad3d predict`` on the CPU, torch and onnxruntime side by side, one run.

Usage: python benchmarks/predict_speed.py [--checkpoint CKPT] [--onnx FILE] [--images 32]
                                         [--repeats 5] [--threads N] [--peer-python PY]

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
* detection alone (RetinaFace, onnxruntime), ms per photo: at full size and at the fast
  path's size (:data:`~dad3dheads.inference.predictor.FAST_DETECT_SIZE`);
* the whole pipeline (detect, crop, network, head layer, test-time views, mapping back;
  no file writing), for each inference setting: ms per one-face photo with one image per
  call, and images/s with ``--images`` images per ``predict_many`` call (crops batched);
  the settings are predict's default (mirror averaging), the same on the ONNX backend,
  mirror + four shifts (``--shift 2``) on either backend, one pass in torch, and the fast
  path (``--fast``).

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


class _Rounds:
    """Timings taken in interleaved rounds: every task once per round, in turn, so that a
    burst of load from another process hits all of them alike rather than one; each task's
    figure is its best round (the cost when nothing interfered; Python's ``timeit`` takes
    the minimum for the same reason) and its median round."""

    def __init__(self) -> None:
        self.tasks: dict[str, tuple[Callable[[], Any], int]] = {}
        self.times: dict[str, list[float]] = {}

    def add(self, name: str, fn: Callable[[], Any], items: int = 1) -> None:
        """Time ``fn``, which handles ``items`` faces or photos."""
        self.tasks[name] = (fn, items)
        self.times[name] = []

    def run(self, rounds: int) -> None:
        for name, (fn, _) in self.tasks.items():  # warm-up: sessions, first calls
            fn()
            _say(f"warmed up {name}")
        for r in range(rounds):
            for name, (fn, _) in self.tasks.items():
                t = time.perf_counter()
                fn()
                self.times[name].append(time.perf_counter() - t)
            _say(f"round {r + 1} of {rounds}")

    def per_item(self, name: str) -> tuple[float, float]:
        """(best, median) seconds per item."""
        ts, n = self.times[name], self.tasks[name][1]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint")
    ap.add_argument("--onnx", help="the checkpoint's .onnx export (default: the cache's)")
    ap.add_argument("--images", type=int, default=32, help="batch of crops / images per call")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument(
        "--fast-checkpoint", default="fast", help="--fast's own network (none: leave it out)"
    )
    ap.add_argument("--peer-python", help="a Python with mediapipe: its face mesh side by side")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    import matplotlib.cbook as cbook
    import onnxruntime as ort
    from PIL import Image

    from dad3dheads.inference import Predictor
    from dad3dheads.inference.default_model import resolve_checkpoint
    from dad3dheads.inference.detector import detect_reduced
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
    base = Predictor(model)
    small = FAST_SETTINGS["detect_max_pixels"]
    detections = {"full size": 2048 * 2048, f"{FAST_DETECT_SIZE} px (--fast)": small}
    for name, pixels in detections.items():
        rounds.add(name, lambda k=pixels: detect_reduced(base.detector, image, k))
    # the whole pipeline, per inference setting
    shifts = {"flip": True, "shift": TTA_SHIFT}
    modes: dict[str, dict[str, Any]] = {
        "default (torch, mirror: 2 passes)": {},
        "default views, --backend onnx": {"backend": "onnx"},
        "mirror + shifts (10 passes), torch": shifts,
        "mirror + shifts (10 passes), onnx": {**shifts, "backend": "onnx"},
        "one pass, torch (--no-flip)": {"flip": False},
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
        kw = {**kw, **({"onnx": net_onnx.path} if kw.get("backend") == "onnx" else {})}
        p = Predictor(net_model, detector=base.detector, batch_size=N, **kw)
        rounds.add(f"{name} one", lambda p=p: [p.predict(image) for _ in range(4)], 4)
        rounds.add(f"{name} many", lambda p=p: p.predict_many(images), N)
    peer = _Peer(args.peer_python) if args.peer_python else None
    peers = {
        "MediaPipe face mesh, static image (detection + 468 points)": "image",
        "MediaPipe face mesh, video mode (tracked, per frame)": "video",
    }
    if peer is not None:
        for name, mode in peers.items():
            rounds.add(name, lambda m=mode: peer.run(m, 4), 4)
    with torch.no_grad():
        rounds.run(R)
    if peer is not None:
        peer.close()

    print(
        f"{datetime.date.today()}, {_cpu()}, {os.cpu_count()} cores; torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), onnxruntime {ort.__version__} "
        f"({network.session.get_session_options().intra_op_num_threads} threads); input {S} px; "
        f"grace_hopper.jpg 512 x 600, one face; load average {load_before} before, "
        f"{_load()} after"
    )
    print(
        f"\n(each figure: best of {R} interleaved rounds, the median round in brackets)"
        f"\n\n| network + head layer, ms per face | batch 1 | batch {N} |"
    )
    print("|---|---|---|")

    def ms(name: str) -> str:
        best, median = rounds.per_item(name)
        return f"{1000 * best:.2f} ({1000 * median:.2f})"

    for tag in nets:
        for name in (f"torch{tag}", f"onnxruntime{tag}"):
            print(f"| {name} | {ms(f'{name} 1')} | {ms(f'{name} {N}')} |")
    print("\n| detection only | ms per photo |")
    print("|---|---|")
    for name in detections:
        print(f"| {name} | {ms(name)} |")
    print(f"\n| whole predict | ms per one-face photo, 1 per call | images/s, {N} per call |")
    print("|---|---|---|")
    for name in modes:
        best, median = rounds.per_item(f"{name} many")
        print(f"| {name} | {ms(f'{name} one')} | {1 / best:.1f} ({1 / median:.1f}) |")
    if peer is not None:
        print(f"\n| peer on the same photo ({peer.version}) | ms per photo |")
        print("|---|---|")
        for name in peers:
            print(f"| {name} | {ms(name)} |")


if __name__ == "__main__":
    main()
