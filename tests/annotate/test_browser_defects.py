"""Issue 38's page defects, in a real browser (headless Chromium): each of these failed
before its fix.

* 2: pressing on a pin takes the nearest pin within reach, not the last one drawn;
* 4: the hint banner and the gaps of the photo's tool bar pass clicks to the photo;
* 6: on a local server the Token field stays hidden (a ``display`` rule overrode
  ``hidden``), and Tab never lands in it;
* 10: "cannot be reached" goes away once the server answers again;
* 11: at 1280 x 720 the tool bar is one row and the Pins and Attributes panels start
  above the fold.
"""

from __future__ import annotations

import json
import urllib.request
from collections.abc import Iterator
from typing import Any

import pytest

from tests.annotate import test_browser
from tests.annotate.test_browser import sync_api, tool

pytestmark = [pytest.mark.browser, *test_browser.pytestmark]


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[str]:
    tmp = tmp_path_factory.mktemp("defects")
    tool.init_project(tmp / "proj", tool.astronaut_png(tmp))
    with tool.serve(tmp / "proj", tmp / "server.log") as base:
        yield base


@pytest.fixture
def page_of(server: str) -> Iterator[Any]:
    """``page_of(width, height)``: the tool's page at that size; errors are checked after."""
    with sync_api.sync_playwright() as p:
        browser = tool.launch(p)
        errors: list[str] = []

        def make(width: int = 1400, height: int = 860) -> Any:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
            page.on(
                "console",
                lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None,
            )
            tool.open_tool(page, server)
            return page

        yield make
        browser.close()
        # the test that cuts the server off makes the browser log its failed requests
        assert not [e for e in errors if "ERR_FAILED" not in e], errors


def _put_pins(base: str, pins: list[dict]) -> None:
    version = tool.get_json(base, "api/images/1")["version"]
    body = json.dumps({"pins": pins, "base_version": version}).encode()
    req = urllib.request.Request(
        base + "api/images/1/pins",
        data=body,
        method="PUT",
        headers={"Content-Type": "application/json", "X-Annotator": "tester"},
    )
    urllib.request.urlopen(req, timeout=60).close()


def test_a_press_takes_the_nearest_pin(server, page_of):
    page = page_of()
    tool.zoom_on(page, 225, 130, 2.0)
    # two pins 5 screen px apart; the later one drawn on top used to win any press
    a = (200.0, 120.0)
    ax, _ = tool.to_client(page, *a)
    one = tool.to_client(page, a[0] + 1, a[1])
    px_per_image_px = one[0] - ax
    b = (a[0] + 5.0 / px_per_image_px, a[1])
    _put_pins(
        server, [{"vertex": 100, "x": a[0], "y": a[1]}, {"vertex": 200, "x": b[0], "y": b[1]}]
    )
    page.reload()
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    tool.zoom_on(page, 225, 130, 2.0)
    start = tool.to_client(page, a[0] - 1.0 / px_per_image_px, a[1])  # 1 px off a, 6 off b
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(start[0], start[1] + 30, steps=5)
    page.mouse.up()
    tool.idle(page)
    pins = tool.get_json(server, "api/images/1")["pins"]
    assert pins[1]["x"] == pytest.approx(b[0], abs=0.02)  # stored to 0.01 px
    assert pins[1]["y"] == pytest.approx(b[1], abs=0.02)
    assert pins[0]["y"] > a[1] + 5  # the nearest pin moved, the other did not


def test_the_hint_and_the_tool_bar_gaps_pass_clicks_to_the_photo(page_of):
    page = page_of()
    under = page.evaluate(
        """() => {
          const at = (el, fx, fy) => {
            const r = el.getBoundingClientRect();
            const hit = document.elementFromPoint(r.left + fx * r.width, r.top + fy * r.height);
            return hit && hit.id;
          };
          const hint = document.querySelector("[data-testid=hint]");
          if (!hint.textContent) hint.textContent = "a hint over the photo";
          const bar = document.querySelector(".stage-tools");
          // the bar's top-left corner: its padding, no control there
          const r = bar.getBoundingClientRect();
          const gap = document.elementFromPoint(r.left + 2, r.top + 1);
          return [at(hint, 0.5, 0.5), gap && gap.id];
        }"""
    )
    assert under == ["image-canvas", "image-canvas"], under


def test_an_unsigned_edit_is_not_sent_and_asks_for_a_name(server, page_of):
    """Defect 8: 36 of 48 edits were "anonymous". Now nothing is sent without a name."""
    page = page_of()
    before = tool.get_json(server, "api/images/1")["version"]
    page.fill("#annotator", "")
    page.dispatch_event("#annotator", "change")
    tool.drag_mesh_to(page, tool.landmark_px(server, 30), (226.0, 150.0))
    assert tool.get_json(server, "api/images/1")["version"] == before
    assert "Annotator" in page.locator("#message").inner_text()
    assert page.evaluate("() => document.activeElement.id") == "annotator"
    page.fill("#annotator", "tester")
    page.dispatch_event("#annotator", "change")
    assert "Annotator" not in page.locator("#message").inner_text()


def test_a_local_server_hides_the_token_field_and_tab_skips_it(page_of):
    page = page_of()
    assert not page.locator("#token-field").is_visible()
    page.focus("#annotator")
    for _ in range(6):
        page.keyboard.press("Tab")
        assert page.evaluate("() => document.activeElement.id") != "token"


def test_cannot_be_reached_clears_when_the_server_answers_again(server, page_of):
    page = page_of()
    tool.zoom_on(page, 225, 130, 2.0)
    page.route("**/api/images/1/pins*", lambda route: route.abort())
    tool.drag_mesh_to(page, tool.landmark_px(server, 30), (226.0, 150.0))
    message = page.locator("#message")
    assert "cannot be reached" in message.inner_text()
    page.unroute("**/api/images/1/pins*")
    tool.drag_mesh_to(page, tool.landmark_px(server, 8), (230.0, 215.0))
    assert "cannot be reached" not in message.inner_text()


def test_at_1280_by_720_one_tool_bar_row_and_the_panels_above_the_fold(page_of):
    page = page_of(1280, 720)
    bar, tops = page.evaluate(
        """() => [document.querySelector('.toolbar').getBoundingClientRect().height,
                  Object.fromEntries([...document.querySelectorAll('.panels > *')].map(e =>
                    [(e.querySelector('h2') || e).textContent.trim().split(/\\s/)[0],
                     e.getBoundingClientRect().top]))]"""
    )
    assert bar <= 48, bar
    assert tops["Pins"] < 720 - 40 and tops["Attributes"] < 720 - 20, tops


@pytest.fixture(scope="module")
def suggested(tmp_path_factory) -> Iterator[str]:
    """A project pre-annotated by the shipped model (suggested pins on the astronaut)."""
    tmp = tmp_path_factory.mktemp("suggested")
    out = tool.dad3d(
        "annotate", "init", str(tmp / "proj"), "--images", str(tool.astronaut_png(tmp))
    )
    assert out.returncode == 0, out.stderr
    with tool.serve(tmp / "proj", tmp / "server.log") as base:
        yield base


def test_dragging_a_suggestion_accepts_it_where_it_is_dropped_in_one_edit(suggested, page_of):
    """Defect 3: dragging a hollow suggestion did nothing; now one gesture, one edit."""
    before = tool.get_json(suggested, "api/images/1")
    (first, *_) = [p for s in before["suggestions"] for p in s["pins"]]
    page = page_of_server(page_of, suggested)
    tool.zoom_on(page, first["x"], first["y"], 2.0)
    a = tool.to_client(page, first["x"], first["y"])
    b = tool.to_client(page, first["x"] + 12, first["y"] + 8)
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move(*b, steps=6)
    page.mouse.up()
    tool.idle(page)
    after = tool.get_json(suggested, "api/images/1")
    assert after["version"] == before["version"] + 1  # one edit: one fit
    (pin,) = after["pins"]
    key = "vertex" if "vertex" in first else "face"
    assert pin[key] == first[key]
    assert (pin["x"], pin["y"]) == (
        pytest.approx(first["x"] + 12, abs=0.6),
        pytest.approx(first["y"] + 8, abs=0.6),
    )
    # that point moved, the rest of the face stayed (the suggestion anchors it): the
    # dragged jaw point follows most of the 14.4 px drag, its jaw line bends with it, the
    # face's inner points (brows, nose, eyes, mouth) move less than a quarter of it
    # (measured: 11.1 px; 2.4, 1.8, 2.9, 1.8 px at most)
    import numpy as np

    prior = np.asarray(before["suggestions"][0]["fit"]["landmarks_68"])
    now = np.asarray(after["fit"]["landmarks_68"])
    moved = np.linalg.norm(now - prior, axis=1)
    drag = float(np.hypot(12, 8))
    assert moved[0] > 0.6 * drag, moved[0]
    assert moved[17:].max() < 0.25 * drag, moved[17:].max()


def test_switching_to_68_points_on_a_pin_fit_asks_first(suggested, page_of):
    """Defect 5: m then one click replaced an 18-pin fit by a 1-point fit."""
    suggestions = [
        p for s in tool.get_json(suggested, "api/images/1")["suggestions"] for p in s["pins"]
    ]
    pins = [
        {k: p[k] for k in ("vertex", "face", "bary", "x", "y") if k in p} for p in suggestions[:18]
    ]
    _put_pins(suggested, pins)
    page = page_of_server(page_of, suggested)
    before = tool.get_json(suggested, "api/images/1")
    page.evaluate("() => document.activeElement.blur()")  # out of the Annotator field
    page.keyboard.press("m")
    asked: list[str] = []
    page.once("dialog", lambda d: (asked.append(d.message), d.dismiss()))
    page.mouse.click(*tool.to_client(page, 230.0, 140.0))
    tool.idle(page)
    assert asked and "18 pins" in asked[0]
    kept = tool.get_json(suggested, "api/images/1")
    assert kept["version"] == before["version"] and kept["mode"] == "pins"
    page.once("dialog", lambda d: d.accept())
    page.mouse.click(*tool.to_client(page, 230.0, 140.0))
    tool.idle(page)
    assert tool.get_json(suggested, "api/images/1")["mode"] == "points68"


def page_of_server(page_of, base: str) -> Any:
    """The page of another server than the module's default one."""
    page = page_of()
    tool.open_tool(page, base)
    return page


# ------------------------------------------------------------------ the work queue
@pytest.fixture(scope="module")
def three(tmp_path_factory) -> Iterator[str]:
    """A project of three photos (the astronaut, mirrored, and cropped)."""
    from PIL import Image

    tmp = tmp_path_factory.mktemp("three")
    photos = tmp / "photos"
    photos.mkdir()
    base = Image.open(tool.astronaut_png(tmp))
    base.save(photos / "astronaut.png")
    base.transpose(Image.Transpose.FLIP_LEFT_RIGHT).save(photos / "mirrored.png")
    base.crop((50, 0, 450, 400)).save(photos / "cropped.png")
    tool.init_project(tmp / "proj", photos)
    with tool.serve(tmp / "proj", tmp / "server.log") as url:
        yield url


def test_the_work_queue_counts_filters_searches_and_done_and_next(three, page_of):
    page = page_of_server(page_of, three)
    count = page.locator("[data-testid=queue-count]")
    items = page.locator("[data-testid=image-item]")
    assert count.inner_text() == "0 / 3 done" and items.count() == 3
    page.wait_for_function(
        "() => [...document.querySelectorAll('[data-testid=thumb]')]"
        ".filter(i => i.complete && i.naturalWidth > 0).length === 3"
    )  # a thumbnail per image, loaded through the API
    first = page.evaluate("() => window.dad3d.state().imageId")
    page.evaluate("() => document.activeElement.blur()")
    page.keyboard.press("d")  # done and next
    page.wait_for_function(f"() => window.dad3d.state().imageId !== {first}")
    tool.idle(page)
    assert tool.get_json(three, f"api/images/{first}")["status"] == "done"
    assert count.inner_text() == "1 / 3 done"
    page.select_option("[data-testid=image-filter]", "done")
    assert items.count() == 1
    page.select_option("[data-testid=image-filter]", "unfinished")
    assert items.count() == 2
    page.select_option("[data-testid=image-filter]", "all")
    page.fill("[data-testid=image-search]", "mirr")
    assert items.count() == 1 and "mirrored" in items.first.inner_text()
    page.fill("[data-testid=image-search]", "")
    # u: the next image not done, skipping the done one
    page.evaluate("() => document.activeElement.blur()")
    second = page.evaluate("() => window.dad3d.state().imageId")
    page.keyboard.press("u")
    page.wait_for_function(f"() => window.dad3d.state().imageId !== {second}")
    assert page.evaluate("() => window.dad3d.state().imageId") != first


def test_the_360_view_is_paused_without_a_gpu(page_of):
    """Headless Chromium draws WebGL in software (SwiftShader): the turntable starts paused
    (its frames took the main thread from the fit), and t plays it."""
    page = page_of()
    renderer = page.evaluate(
        """() => { const gl = document.createElement('canvas').getContext('webgl');
                   const i = gl.getExtension('WEBGL_debug_renderer_info');
                   return gl.getParameter(i ? i.UNMASKED_RENDERER_WEBGL : gl.RENDERER); }"""
    )
    button = page.locator("#turntable-play")
    if "swiftshader" not in renderer.lower():  # pragma: no cover - a GPU machine
        pytest.skip(f"WebGL runs on {renderer!r} here, not in software")
    assert button.inner_text() == "play (t)" and button.get_attribute("aria-pressed") == "false"
    page.evaluate("() => document.activeElement.blur()")
    page.keyboard.press("t")
    assert button.inner_text() == "pause (t)"


def test_pins_are_listed_by_name_the_track_is_shown_and_the_mesh_comes_as_bytes(suggested, page_of):
    """Defect 12 (pins listed as ``f3315 -> x, y``), the track in the page, the binary mesh."""
    page = page_of_server(page_of, suggested)
    assert page.locator("[data-testid=track]").inner_text() == "main"
    page.keyboard.press("a")  # accept every suggestion
    tool.idle(page)
    names = page.locator("[data-testid=pin-name]").all_inner_texts()
    assert names and not any(n.startswith(("v", "f")) and n[1].isdigit() for n in names), names
    assert any(n.startswith("nose tip") for n in names), names
    meshes = page.evaluate(
        "() => performance.getEntriesByType('resource').map(e => e.name)"
        ".filter(n => n.includes('/mesh'))"
    )
    assert meshes and all("format=binary" in m for m in meshes), meshes


def test_reviewer_mode_shows_fq_compares_tracks_and_accepts_or_rejects(suggested, page_of):
    """Review: the panel (v) shows the image's F_Q over its tracks and offers the other
    track to compare; reject needs a comment and sends the image back, accept marks it done."""
    ann = tool.get_json(suggested, "api/images/1")
    suggestions = [p for s in ann["suggestions"] for p in s["pins"]]
    keys = ("vertex", "face", "bary", "x", "y")
    pins = [{k: p[k] for k in keys if k in p} for p in suggestions[:10]]
    for track in ("main", "second"):
        version = tool.get_json(suggested, f"api/images/1?track={track}")["version"]
        body = json.dumps({"pins": pins, "base_version": version}).encode()
        req = urllib.request.Request(
            suggested + f"api/images/1/pins?track={track}",
            data=body,
            method="PUT",
            headers={"Content-Type": "application/json", "X-Annotator": f"labeller-{track}"},
        )
        urllib.request.urlopen(req, timeout=60).close()
    page = page_of_server(page_of, suggested)
    page.keyboard.press("v")
    panel = page.locator("[data-testid=review-panel]")
    assert panel.is_visible()
    page.wait_for_function("() => document.querySelector('#review-fq').textContent !== ''")
    assert page.locator("[data-testid=review-fq]").inner_text().startswith("F_Q ")
    options = page.locator("[data-testid=compare-track] option").all_inner_texts()
    assert "second" in options
    page.select_option("[data-testid=compare-track]", "second")
    page.check("[data-testid=show-suggestion]")
    page.click("[data-testid=review-reject]")
    assert "what to fix" in page.locator("#message").inner_text()
    page.fill("[data-testid=review-comment]", "the chin is too low")
    page.click("[data-testid=review-reject]")
    tool.idle(page)
    after = tool.get_json(suggested, "api/images/1")
    assert after["status"] == "in_progress" and after["review"]["comment"] == "the chin is too low"
    page.click("[data-testid=review-accept]")
    tool.idle(page)
    after = tool.get_json(suggested, "api/images/1")
    assert after["status"] == "done" and after["review"]["verdict"] == "accept"
    page.wait_for_function(
        "() => document.querySelector('#review-last').textContent.startsWith('accepted')"
    )


def test_on_a_group_photo_the_annotator_chooses_the_face(tmp_path, page_of):
    """Defect 9: the pre-annotation took the highest score; the page now offers each face,
    and the suggestion (its hollow markers) moves to the one chosen."""
    import numpy as np
    import skimage.data
    from PIL import Image

    face = np.asarray(skimage.data.astronaut())[:300, 80:400]
    photos = tmp_path / "photos"
    photos.mkdir()
    Image.fromarray(np.concatenate([face, face[:, ::-1]], axis=1)).save(photos / "group.png")
    out = tool.dad3d("annotate", "init", str(tmp_path / "proj"), "--images", str(photos))
    assert out.returncode == 0, out.stderr
    with tool.serve(tmp_path / "proj", tmp_path / "server.log") as base:
        page = page_of_server(page_of, base)
        choice = page.locator("[data-testid=face-choice]")
        assert choice.is_visible() and choice.locator("option").count() == 2
        before = tool.get_json(base, "api/images/1")["suggestions"][0]["bbox"]
        other = next(o for o in ("0", "1") if o != choice.evaluate("(e) => e.value"))
        choice.select_option(other)
        tool.idle(page)
        after = tool.get_json(base, "api/images/1")["suggestions"][0]
        assert after["chosen"] and abs(after["bbox"][0] - before[0]) > 50
        shown = page.evaluate("() => window.dad3d.suggestions()")
        assert abs(shown[0]["x"] - after["pins"][0]["x"]) < 0.01  # the page's markers moved
