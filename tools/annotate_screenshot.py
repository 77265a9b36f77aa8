"""Screenshot of the annotation tool (docs/images/annotate.png), driven as a user would.

Makes a project with scikit-image's astronaut photo (public domain), serves it,
opens the page in headless Chromium, pins six points of the mesh by mouse (five
dragged from the projected mesh in the photo, one picked in the 3D view and then
placed in the photo), turns the 3D view a little and saves a screenshot::

    python tools/annotate_screenshot.py [--out docs/images/annotate.png]

Needs playwright (the Python package) and a Chromium binary (``chromium`` on the
PATH; Playwright's own browser download is not used). The functions here also
drive tests/annotate/test_browser.py, so the picture is what the test checks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "docs" / "images" / "annotate.png"

#: Chromium flags for containers: no sandbox, software WebGL (SwiftShader)
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader"]

#: Where some of the 68 landmarks are on the astronaut photo (pixels; DAD-3DNet's
#: prediction, rounded): iBUG index -> (x, y)
ASTRONAUT_TARGETS: dict[int, tuple[float, float]] = {
    36: (194.0, 101.0),  # right eye, outer corner
    45: (259.0, 105.0),  # left eye, outer corner
    30: (225.0, 126.0),  # nose tip
    48: (206.0, 144.0),  # mouth, right corner
    54: (241.0, 146.0),  # mouth, left corner
    8: (222.0, 174.0),  # chin
}


# ------------------------------------------------------------------ project and server


def astronaut_png(folder: Path) -> Path:
    from PIL import Image
    from skimage import data

    path = folder / "astronaut.png"
    Image.fromarray(data.astronaut()).save(path)
    return path


def dad3d(*args: str, **kwargs: Any) -> subprocess.CompletedProcess[str]:
    """Run the ``dad3d`` command line of this checkout."""
    cmd = [sys.executable, "-m", "dad3dheads.cli.main", *args]
    return subprocess.run(cmd, capture_output=True, text=True, check=False, **kwargs)


def init_project(project: Path, images: Path) -> None:
    out = dad3d("annotate", "init", str(project), "--images", str(images), "--no-suggest")
    if out.returncode != 0:
        raise RuntimeError(f"dad3d annotate init failed:\n{out.stdout}\n{out.stderr}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def serve(project: Path, log: Path, timeout: float = 90.0) -> Iterator[str]:
    """``dad3d annotate serve`` on a free port, until the block ends; yields its URL."""
    port = free_port()
    cmd = [sys.executable, "-m", "dad3dheads.cli.main", "annotate", "serve", str(project)]
    with log.open("w") as log_file:
        proc = subprocess.Popen(
            [*cmd, "--port", str(port)], stdout=log_file, stderr=subprocess.STDOUT
        )
        try:
            url = f"http://127.0.0.1:{port}/"
            _wait_for(url + "api/info", proc, log, timeout)
            yield url
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _wait_for(url: str, proc: subprocess.Popen[bytes], log: Path, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited ({proc.returncode}):\n{log.read_text()}")
        with contextlib.suppress(urllib.error.URLError, ConnectionError):
            urllib.request.urlopen(url, timeout=2).close()
            return
        time.sleep(0.25)
    raise RuntimeError(f"the server did not answer within {timeout:.0f} s:\n{log.read_text()}")


def get_json(base: str, path: str) -> Any:
    with urllib.request.urlopen(base + path.lstrip("/"), timeout=30) as r:
        return json.load(r)


# ------------------------------------------------------------------ the page


def launch(playwright: Any) -> Any:
    """Headless Debian Chromium (Playwright's own download does not work here)."""
    exe = shutil.which("chromium")
    if exe is None:
        raise RuntimeError("no chromium on the PATH")
    return playwright.chromium.launch(executable_path=exe, headless=True, args=CHROMIUM_ARGS)


def open_tool(page: Any, base: str, annotator: str = "tester") -> None:
    """Open the page and sign in as ``annotator`` (every edit is signed)."""
    page.goto(base)
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    page.fill("#annotator", annotator)
    page.dispatch_event("#annotator", "change")
    page.evaluate("() => document.activeElement.blur()")  # keys go to the tool again


def idle(page: Any) -> None:
    """Wait until every edit the page queued has been answered (and drawn)."""
    page.evaluate("() => window.dad3d.idle()")
    page.wait_for_timeout(50)  # one animation frame for the redraw


def landmark_px(base: str, index: int) -> tuple[float, float]:
    """Where the current fit puts landmark ``index`` (from the mesh and the topology)."""
    topology = get_json(base, "api/topology")
    mesh = get_json(base, "api/images/1/mesh")["vertices_px"]
    face = topology["faces"][topology["landmarks_68"]["face"][index]]
    bary = topology["landmarks_68"]["bary"][index]
    x = sum(b * mesh[v][0] for b, v in zip(bary, face, strict=True))
    y = sum(b * mesh[v][1] for b, v in zip(bary, face, strict=True))
    return x, y


def to_client(page: Any, x: float, y: float) -> tuple[float, float]:
    cx, cy = page.evaluate("([x, y]) => window.dad3d.imageToClient(x, y)", [x, y])
    return cx, cy


def drag_mesh_to(page: Any, start: tuple[float, float], target: tuple[float, float]) -> None:
    """Way (b): press on the projected mesh at ``start``, drag, release on ``target``."""
    a = to_client(page, *start)
    b = to_client(page, *target)
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, steps=4)
    page.mouse.move(*b, steps=4)
    page.mouse.up()
    idle(page)


def pick_in_3d_then_place(page: Any, point: dict[str, Any], target: tuple[float, float]) -> str:
    """Way (a): click a mesh point in the 3D view, then its pixel in the photo; returns
    the hint the page showed between the two clicks."""
    where = page.evaluate("(p) => window.dad3d.meshPointToClient3d(p)", point)
    if where is None:
        raise RuntimeError(f"mesh point {point} is not in the 3D view")
    page.mouse.click(*where)
    hint = str(page.locator("[data-testid=hint]").inner_text())
    page.mouse.click(*to_client(page, *target))
    idle(page)
    return hint


def zoom_on(page: Any, x: float, y: float, factor: float) -> None:
    """Wheel-zoom the photo about image pixel ``(x, y)`` (the view's 0.0015 per unit)."""
    import math

    page.mouse.move(*to_client(page, x, y))
    page.mouse.wheel(0, -math.log(factor) / 0.0015)
    page.wait_for_timeout(50)


def center_on(page: Any, x: float, y: float) -> None:
    """Pan (a right-button drag) so that image pixel ``(x, y)`` is mid-canvas."""
    box = page.locator("[data-testid=image-canvas]").bounding_box()
    a = to_client(page, x, y)
    page.mouse.move(*a)
    page.mouse.down(button="right")
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2, steps=5)
    page.mouse.up(button="right")


def place_astronaut_pins(page: Any, base: str) -> str:
    """The six pins: five by dragging the mesh in the photo, the chin via the 3D view.
    Returns the hint shown after the 3D pick."""
    targets = list(ASTRONAUT_TARGETS.items())
    for index, target in targets[:-1]:
        drag_mesh_to(page, landmark_px(base, index), target)
    index, target = targets[-1]
    topology = get_json(base, "api/topology")
    point = {
        "face": topology["landmarks_68"]["face"][index],
        "bary": topology["landmarks_68"]["bary"][index],
    }
    return pick_in_3d_then_place(page, point, target)


def orbit_3d(page: Any, dx: float, dy: float) -> None:
    box = page.locator("[data-testid=textured-canvas]").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + dx, cy + dy, steps=6)
    page.mouse.up()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        init_project(root / "proj", astronaut_png(root))
        with serve(root / "proj", root / "server.log") as base, sync_playwright() as p:
            browser = launch(p)
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            open_tool(page, base)
            zoom_on(page, 225, 130, 1.8)
            center_on(page, 225, 150)
            place_astronaut_pins(page, base)
            page.evaluate("() => window.dad3d.setTurntable(0.8)")  # a three-quarter view
            orbit_3d(page, 55, 8)
            page.mouse.move(*to_client(page, *ASTRONAUT_TARGETS[30]))  # hover: a residual
            page.wait_for_timeout(300)
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
