"""Pre-annotation: the shipped network's guess for a photo, as a starting point.

The network (:class:`~dad3dheads.inference.Predictor`) finds the heads of a
photo; the best one (the detector's highest score) gives 68 landmarks. From
them :meth:`~dad3dheads.annotate.head.HeadContext.suggestion` makes the
suggested pins (each landmark's point of the project's head model on its
predicted pixel) and the prior fit (the head model fitted to the 68 points
under the pinhole camera), which every later re-fit of the image pulls toward.
The network is loaded on first use and shared; one prediction runs at a time.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from .head import HeadContext

__all__ = ["Suggester"]


class Suggester:
    """Pre-annotates photos with a trained network (module docstring).

    Args:
        head: the project's head model and fitter.
        checkpoint: a ``dad3d train`` checkpoint or a shipped model's name; default the
            shipped default model.
    """

    def __init__(self, head: HeadContext, checkpoint: str | Path | None = None) -> None:
        self.head = head
        self.checkpoint = checkpoint
        self._predictor: Any = None
        self._lock = threading.Lock()

    @property
    def model_name(self) -> str:
        return "default" if self.checkpoint is None else str(self.checkpoint)

    def _load(self) -> Any:
        if self._predictor is None:
            from ..inference import Predictor

            self._predictor = Predictor.load(self.checkpoint)
        return self._predictor

    def __call__(
        self, path: str | Path, box: tuple[float, float, float, float] | None = None
    ) -> dict[str, Any]:
        """The suggestion for the photo at ``path`` (read as displayed): for the face the
        detector scores highest, or for the face box ``box`` ``[x, y, w, h]`` (pixels) the
        annotator chose. It lists every face found (``faces``: box and score, best first)
        so that the annotator can choose another."""
        from ..data.images import load_rgb

        image = load_rgb(path)
        height, width = image.shape[:2]
        with self._lock:
            predictor = self._load()
            found = predictor.predict(image)
            chosen = found if box is None else predictor.predict(image, boxes=[box])
        faces = [
            {"bbox": [round(float(v), 2) for v in h.bbox], "score": round(float(h.score), 5)}
            for h in sorted(found.heads, key=lambda h: -h.score)
        ]
        if not chosen.heads:
            out = self.head.suggestion(
                width, height, None, model=self.model_name, score=None, bbox=None
            )
            return {**out, "faces": faces}
        best = max(chosen.heads, key=lambda h: h.score)
        out = self.head.suggestion(
            width,
            height,
            # the jaw on the model's own points (the fit's), not on the silhouette
            fixed
            if (fixed := getattr(best, "landmarks_68_3d", None)) is not None
            else best.landmarks_68,
            model=self.model_name,
            score=None if box is not None else round(float(best.score), 5),
            bbox=[round(float(v), 2) for v in best.bbox],
        )
        return {**out, "faces": faces, "chosen": box is not None}
