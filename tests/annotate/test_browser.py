"""The annotation tool's front end in a real browser (headless Chromium).

A project with the astronaut photo is served by ``dad3d annotate serve``; pins are
placed by mouse both ways the tool offers (dragging the projected mesh in the
photo; picking a point in the 3D view, then its pixel), the fit must follow, and
the pins must still be there after a reload. The page must raise no error.

Driven by the functions of tools/annotate_screenshot.py (which makes the docs'
screenshot the same way). Set DAD3D_SCREENSHOT=PATH to keep the final screenshot.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

if shutil.which("chromium") is None and os.environ.get("DAD3D_REQUIRE_BROWSER"):
    raise RuntimeError("DAD3D_REQUIRE_BROWSER is set but chromium is not on the PATH")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(shutil.which("chromium") is None, reason="no chromium on the PATH"),
]
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")

TOOL = Path(__file__).resolve().parents[2] / "tools" / "annotate_screenshot.py"


def _load_tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("annotate_screenshot", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


tool = _load_tool()


@pytest.fixture
def tool_server(tmp_path: Path) -> Iterator[str]:
    """``dad3d annotate serve`` of a new project with the astronaut photo; its URL."""
    tool.init_project(tmp_path / "proj", tool.astronaut_png(tmp_path))
    with tool.serve(tmp_path / "proj", tmp_path / "server.log") as base:
        yield base


@pytest.fixture
def tool_page(tool_server: str) -> Iterator[tuple[Any, list[str]]]:
    """The tool's page and the errors it raised (uncaught exceptions, console errors)."""
    with sync_api.sync_playwright() as p:
        browser = tool.launch(p)
        page = browser.new_page(viewport={"width": 1400, "height": 860})
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        page.on(
            "console",
            lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None,
        )
        tool.open_tool(page, tool_server)
        yield page, errors
        browser.close()


def _pin_items(page: Any) -> list[tuple[float, float]]:
    items = page.locator("[data-testid=pin-item]")
    return [
        (float(items.nth(i).get_attribute("data-x")), float(items.nth(i).get_attribute("data-y")))
        for i in range(items.count())
    ]


def test_pins_by_mouse_refit_and_survive_a_reload(
    tool_server: str, tool_page: tuple[Any, list[str]], tmp_path: Path
) -> None:
    server = tool_server
    page, errors = tool_page
    before = tool.get_json(server, "api/images/1")
    start = np.array([tool.landmark_px(server, k) for k in tool.ASTRONAUT_TARGETS])
    tool.zoom_on(page, 225, 130, 2.0)  # the face fills the view: easier to hit

    # way (b), five times: press on the projected mesh, drag to the pixel, release
    targets = list(tool.ASTRONAUT_TARGETS.items())
    for n, (index, target) in enumerate(targets[:-1], start=1):
        tool.drag_mesh_to(page, tool.landmark_px(server, index), target)
        assert len(tool.get_json(server, "api/images/1")["pins"]) == n, errors
    # way (a): pick the chin's point in the 3D view, then click its pixel
    index, target = targets[-1]
    topology = tool.get_json(server, "api/topology")
    chin = {
        "face": topology["landmarks_68"]["face"][index],
        "bary": topology["landmarks_68"]["bary"][index],
    }
    hint = tool.pick_in_3d_then_place(page, chin, target)
    assert "picked" in hint.lower()

    after = tool.get_json(server, "api/images/1")
    pins = after["pins"]
    assert len(pins) == 6
    assert after["version"] > before["version"]
    assert [p["x"] for p in pins] == pytest.approx([t[0] for _, t in targets], abs=0.02)
    assert [p["y"] for p in pins] == pytest.approx([t[1] for _, t in targets], abs=0.02)
    assert "face" in pins[-1] and "bary" in pins[-1]  # the 3D pick names a triangle
    # the fit moved: its landmarks went to the pins' pixels
    fit = after["fit"]
    assert len(fit["residuals_px"]) == 6
    moved = np.array([tool.landmark_px(server, k) for k in tool.ASTRONAUT_TARGETS])
    goal = np.array([t for _, t in targets])
    assert np.abs(moved - start).max() > 10
    lm68 = np.array(fit["landmarks_68"])[list(tool.ASTRONAUT_TARGETS)]
    np.testing.assert_allclose(lm68, moved, atol=0.05)  # the fit's landmarks are the mesh's
    assert np.linalg.norm(moved - goal, axis=1).max() < 8
    rms_text = page.locator("[data-testid=rms]").inner_text()
    assert re.search(r"rms \d+\.\d+ px", rms_text), rms_text
    assert f"{fit['rms_px']:.2f}" in rms_text

    # a reload shows the same six pins, from the server
    page.reload()
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    shown = np.array(_pin_items(page))
    assert shown.shape == (6, 2)
    np.testing.assert_allclose(shown, [(p["x"], p["y"]) for p in pins], atol=0.01)
    assert tool.get_json(server, "api/images/1")["pins"] == pins

    shots = [tmp_path / "annotate.png"]
    if os.environ.get("DAD3D_SCREENSHOT"):
        shots.append(Path(os.environ["DAD3D_SCREENSHOT"]))
    for shot in shots:
        page.screenshot(path=str(shot))
    assert shots[0].stat().st_size > 10_000
    assert not errors, errors
