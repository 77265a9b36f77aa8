"""The MediaPipe side of ``benchmarks/predict_speed.py --peer-python``: run under a Python
that has ``mediapipe`` (0.10.x, whose wheel carries its face models), never imported by
dad3dheads (its protobuf pin clashes with onnx's, so it lives in a virtual environment of
its own).

Protocol on stdin / stdout, one line each: the parent sends ``MODE COUNT`` (MODE
``image``: ``FaceMesh(static_image_mode=True)``, face detection and the 468-point mesh
on every call; ``video``: ``static_image_mode=False``, the mesh tracked from the
previous call's face, detection only when it is lost); the child answers with the
seconds the COUNT calls took and the faces the last call found. ``quit`` ends it.
"""

from __future__ import annotations

import sys
import time

import matplotlib.cbook as cbook
import mediapipe as mp
import numpy as np
from PIL import Image


def main() -> None:
    image = np.asarray(Image.open(cbook.get_sample_data("grace_hopper.jpg")).convert("RGB"))
    meshes = {
        mode: mp.solutions.face_mesh.FaceMesh(
            static_image_mode=mode == "image", max_num_faces=1, refine_landmarks=False
        )
        for mode in ("image", "video")
    }
    print(f"ready mediapipe {mp.__version__}", flush=True)
    for line in sys.stdin:
        words = line.split()
        if not words or words[0] == "quit":
            break
        mode, count = words[0], int(words[1])
        t = time.perf_counter()
        for _ in range(count):
            result = meshes[mode].process(image)
        faces = len(result.multi_face_landmarks or [])
        print(f"{time.perf_counter() - t:.6f} {faces}", flush=True)


if __name__ == "__main__":
    main()
