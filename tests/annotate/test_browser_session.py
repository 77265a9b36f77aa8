"""A five-image annotation session in a real browser (headless Chromium), as a team runs it
(issue 38): the photos pre-annotated by the shipped model; on each, 12 points corrected by
dragging their suggested markers to the ground-truth pixels; done and next (d); then a
reviewer accepts each one. No reload, no console error, and on every image the final
labelling's 68 landmarks are no further from the 68 ground-truth points (NME, outer-eye
normalised) than the pre-annotation's.

The photos are five of 300-W's validation faces (``../shared/real-faces/val``, research
use only, never copied into the repository): skipped where they are absent.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.annotate import test_browser
from tests.annotate.test_browser import sync_api, tool

pytestmark = [pytest.mark.browser, *test_browser.pytestmark]

REAL = Path(__file__).resolve().parents[3] / "shared" / "real-faces" / "val"
#: the corrected points: jaw ends, quarters and chin, brows, nose tip, outer eye corners,
#: mouth corners (iBUG 68 indices)
CORRECTED = (0, 4, 8, 12, 16, 19, 24, 30, 36, 45, 48, 54)


def _nme(points, truth) -> float:
    p, t = np.asarray(points, np.float64), np.asarray(truth, np.float64)
    return float(np.linalg.norm(p - t, axis=1).mean() / np.linalg.norm(t[36] - t[45]))


@pytest.mark.skipif(not (REAL / "annotations.json").is_file(), reason=f"{REAL} is absent")
def test_five_images_pre_annotated_corrected_done_and_reviewed(tmp_path):
    records = json.loads((REAL / "annotations.json").read_text())[:5]
    photos = tmp_path / "photos"
    photos.mkdir()
    truth = {}
    for r in records:
        name = Path(r["image"]).name
        shutil.copy(REAL / r["image"], photos / name)
        truth[name] = np.asarray(r["landmarks_68"], np.float64)
    out = tool.dad3d("annotate", "init", str(tmp_path / "proj"), "--images", str(photos))
    assert out.returncode == 0, out.stderr
    with (
        tool.serve(tmp_path / "proj", tmp_path / "server.log") as base,
        sync_api.sync_playwright() as p,
    ):
        browser = tool.launch(p)
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        tool.open_tool(page, base)
        before: dict[int, float] = {}
        for _ in range(5):
            image_id = page.evaluate("() => window.dad3d.state().imageId")
            ann = tool.get_json(base, f"api/images/{image_id}")
            gt = truth[ann["original_name"]]
            suggestion = ann["suggestions"][0]
            before[image_id] = _nme(suggestion["fit"]["landmarks_68"], gt)
            for k in CORRECTED:  # drag the suggested marker of landmark k to its pixel
                s = suggestion["pins"][k]
                a = tool.to_client(page, s["x"], s["y"])
                b = tool.to_client(page, *gt[k])
                page.mouse.move(*a)
                page.mouse.down()
                page.mouse.move((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, steps=3)
                page.mouse.move(*b, steps=3)
                page.mouse.up()
                tool.idle(page)
            assert len(tool.get_json(base, f"api/images/{image_id}")["pins"]) == len(CORRECTED)
            page.keyboard.press("d")  # done, and the next image not done
            tool.idle(page)
            page.wait_for_timeout(200)
        listing = tool.get_json(base, "api/images")
        assert [im["status"] for im in listing] == ["done"] * 5
        page.keyboard.press("v")  # reviewer mode: accept each one
        for im in listing:
            page.click(f"[data-testid=image-item][data-id='{im['id']}']")
            page.wait_for_function(f"() => window.dad3d.state().imageId === {im['id']}")
            tool.idle(page)
            page.click("[data-testid=review-accept]")
            tool.idle(page)
        after = {}
        for im in listing:
            ann = tool.get_json(base, f"api/images/{im['id']}")
            assert ann["review"]["verdict"] == "accept" and ann["status"] == "done"
            after[im["id"]] = _nme(ann["fit"]["landmarks_68"], truth[ann["original_name"]])
        browser.close()
    print("\nNME before / after:", {k: (round(before[k], 4), round(after[k], 4)) for k in after})
    assert all(after[k] <= before[k] for k in after), (before, after)
    assert not errors, errors
