"""The network alone against the ONNX graph with its head-model layer, in onnxruntime.

Usage: python benchmarks/network_speed.py [--models default,fast] [--rounds 7]

For each shipped model (or checkpoint path) in ``--models``: DAD-3DNet by itself (crop in,
the parameter vector, the 2D landmarks and the focal length out; what a peer's "network"
figure such as 3DDFA_V2's MobileNet counts), exported here to a temporary ONNX file,
and the full graph of ``dad3d export onnx`` (the same plus the head-model decoder: 4,570
vertices, 68 landmarks, the pose), the one ``predict --backend onnx`` runs. Milliseconds
per face at batch 1 and 32, onnxruntime with one thread per core, each timing 40 calls
(batch 1) or 3 calls (batch 32) back to back, best of ``--rounds`` interleaved rounds (the
median in brackets). The load average is printed: on a shared machine these move by
20-30 % between runs.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
from pathlib import Path

import torch

from _session_rounds import cells, heading, load_average, time_rounds


class _Bare(torch.nn.Module):
    """DAD-3DNet's raw outputs, no head-model layer."""

    def __init__(self, net: torch.nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.net(images)
        extra = () if out.log_focal is None else (out.log_focal,)
        return (out.params, out.landmarks, *extra)


def _export_bare(model: torch.nn.Module, side: int, path: Path) -> None:
    batch = torch.export.Dim("batch", min=1, max=1024)
    with torch.no_grad(), contextlib.redirect_stdout(io.StringIO()):
        program = torch.onnx.export(
            _Bare(model).eval(),
            (torch.zeros(2, 3, side, side),),
            None,
            input_names=["images"],
            dynamic_shapes={"images": {0: batch}},
            dynamo=True,
            external_data=False,
        )
    assert program is not None
    program.save(path, external_data=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="default,fast")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    import onnxruntime as ort

    from dad3dheads.inference.default_model import resolve_checkpoint
    from dad3dheads.inference.onnx_backend import OnnxNetwork, session_options
    from dad3dheads.model.checkpoint import load_model

    load_before = load_average()
    sessions = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.models.split(","):
            model = load_model(resolve_checkpoint(name))
            side = int(model.image_size)
            bare = Path(tmp) / f"{len(sessions)}.onnx"
            _export_bare(model.net.eval(), side, bare)
            opts = session_options(None)
            sessions[f"{name} ({side} px): network alone"] = (
                ort.InferenceSession(str(bare), opts, providers=["CPUExecutionProvider"]),
                side,
            )
            sessions[f"{name} ({side} px): + head-model layer (export onnx)"] = (
                OnnxNetwork.for_model(model).session,
                side,
            )
        times = time_rounds(sessions, args.rounds)
    print(heading(args.rounds, load_before))
    print("| ms per face | batch 1 | batch 32 |\n|---|---|---|")
    for key, t in times.items():
        print(f"| {key} | {' | '.join(cells(t))} |")


if __name__ == "__main__":
    main()
