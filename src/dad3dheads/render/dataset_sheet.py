"""A contact sheet of dataset samples: image, projected 68 landmarks, head box, attributes.

``dad3d dataset sheet``. Drawn here, above the dataset layer it reads
(:mod:`dad3dheads.data`), with :mod:`.overlay` and matplotlib.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..data.format import iter_samples, resolve_root
from ..data.images import load_rgb
from ..geometry.projection import model_view_to_vision_rotation, project_to_image
from ..headmodel.assets import HeadAssets
from .overlay import draw_landmarks, draw_pose_axes

__all__ = ["dataset_sheet"]

_SHORT = {"standard light": "light", "occlusions": "occl", "expression": "expr"}


def dataset_sheet(
    root: str | Path, split: str, assets: HeadAssets, out: Path, *, count: int = 16, cols: int = 4
) -> Path:
    """Draw the first ``count`` samples of ``split`` with their annotations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dataset_dir = resolve_root(root)
    rows = (count + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.6 * rows), dpi=100)
    try:  # closed on an error too: a long-lived process must not keep its figures
        axes = np.atleast_2d(axes)
        for ax in axes.ravel():
            ax.axis("off")
        for k, (rec, ann) in enumerate(iter_samples(dataset_dir, split, assets.num_vertices)):
            if k >= count:
                break
            img = load_rgb(dataset_dir / rec.img_path, exif_orientation=False)
            H = img.shape[0]
            ax = axes.ravel()[k]
            if ann is not None:
                v = torch.from_numpy(ann.vertices)
                lmk = assets.landmarks68(v[None])[0]
                mv, proj = torch.from_numpy(ann.model_view), torch.from_numpy(ann.projection)
                px, _ = project_to_image(lmk, mv, proj, float(H))
                img = draw_landmarks(img, px.numpy(), color=(255, 40, 40), radius=1.5)
                R = model_view_to_vision_rotation(torch.from_numpy(ann.model_view)).numpy()
                x, y, w, h = rec.bbox
                img = draw_pose_axes(img, R, (x + w / 2, y + h / 2), 0.35 * max(w, h))
            ax.imshow(img)
            x, y, w, h = rec.bbox
            ax.add_patch(plt.Rectangle((x, y), w, h, fill=False, color="#ffd700", lw=1))
            attrs = rec.attributes or {}
            text = ", ".join(f"{_SHORT.get(a, a)}={str(v).lower()}" for a, v in attrs.items())
            words, lines, line = text.split(", "), [], ""
            for word in words:
                if len(line) + len(word) > 34:
                    lines.append(line)
                    line = ""
                line = f"{line}, {word}" if line else word
            lines.append(line)
            ax.set_title("\n".join([rec.item_id, *lines]), fontsize=6.5)
        fig.tight_layout()
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out
