"""How far accepted suggestions move the pre-annotation, and the mesh's size per edit.

    python benchmarks/annotate_suggested_pins.py

Pre-annotates the astronaut (skimage) and Grace Hopper (matplotlib) with the shipped
default model, then fits ``n`` of the suggested pins (from the nose tip on: suggestion pins
30, 31, ...), each on its own pixel, the way ``PUT /api/images/{id}/pins`` does (the prior:
the suggestion's fit). Prints the mean and largest distance of the 68 fitted landmarks from
the pre-annotation's, for the pins as suggested (on the prior fit's pixels) and for the
same pins on the network's own pixels (a suggestion stored before issue 38). Then the size
of ``GET /api/images/{id}/mesh`` as JSON and as float32 bytes (``?format=binary``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


def main() -> None:
    import matplotlib
    from fastapi.testclient import TestClient
    from PIL import Image
    from skimage import data

    from dad3dheads.annotate.head import shared_head
    from dad3dheads.annotate.project import init_project
    from dad3dheads.annotate.server import create_app

    head = shared_head("open")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        Image.fromarray(data.astronaut()).save(d / "astronaut.png")
        hopper = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
        init_project(d / "proj", [d / "astronaut.png", hopper], suggest=True)
        with TestClient(create_app(d / "proj")) as c:
            for image, name in ((1, "astronaut"), (2, "grace_hopper")):
                a = c.get(f"/api/images/{image}").json()
                (s,) = a["suggestions"]
                prior = head.prior(s, a["width"], a["height"])
                prior_lm = np.asarray(s["fit"]["landmarks_68"])
                network = np.asarray(s["landmarks_68"])
                for where in ("suggested", "network"):
                    cells = []
                    for n in (1, 2, 3, 5, 6, 12, 68):
                        items = [dict(p) for p in s["pins"]]
                        items = (items[30:] + items[:30])[:n]
                        if where == "network":
                            order = (list(range(30, 68)) + list(range(30)))[:n]
                            for p, i in zip(items, order, strict=True):
                                p["x"], p["y"] = (float(v) for v in network[i])
                        fit = head.fitter.fit(
                            a["width"], a["height"], pins=head.pins(items), prior=prior
                        ).fit
                        moved = np.linalg.norm(head.fitter.landmarks_68(fit) - prior_lm, axis=1)
                        cells.append(f"{n}: {moved.mean():.3f}/{moved.max():.3f}")
                    print(
                        f"{name:13s} pins at the {where:9s} pixels, mean/max px  "
                        + "  ".join(cells)
                    )
                js = c.get(f"/api/images/{image}/mesh")
                binary = c.get(f"/api/images/{image}/mesh?format=binary")
                print(
                    f"{name:13s} mesh: JSON {len(js.content):,} bytes, binary "
                    f"{len(binary.content):,} bytes"
                )


if __name__ == "__main__":
    main()
