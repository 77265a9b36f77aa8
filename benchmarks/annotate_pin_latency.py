"""Pin drop to updated fit on screen, in the annotation tool in a real browser.

Usage: python benchmarks/annotate_pin_latency.py [--drags 15] [--playing]

A project of scikit-image's astronaut photo, pre-annotated by the shipped model, is served
by ``dad3d annotate serve``; headless Debian Chromium (software WebGL: no GPU) opens the
tool and drags ``--drags`` suggested pins a few pixels each, one at a time. Each figure is
the time from the mouse release to the page having drawn the new fit (its edit answered,
the new mesh fetched and drawn: ``window.dad3d.idle()`` and one animation frame), and,
from the server's answers, the PUT (the fit on the server) and the mesh request alone
(Resource Timing). The 360-degree view is paused (the default without a GPU) unless
``--playing``. Medians and the range; the load average before and after.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "annotate_screenshot.py"


def _tool():
    spec = importlib.util.spec_from_file_location("annotate_screenshot", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drags", type=int, default=15)
    ap.add_argument("--playing", action="store_true", help="the 360-degree view playing")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    tool = _tool()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        photo = tool.astronaut_png(tmp)
        out = tool.dad3d("annotate", "init", str(tmp / "proj"), "--images", str(photo))
        if out.returncode != 0:
            raise SystemExit(out.stderr)
        with tool.serve(tmp / "proj", tmp / "server.log") as base, sync_playwright() as p:
            browser = tool.launch(p)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            tool.open_tool(page, base)
            renderer = page.evaluate(
                """() => { const gl = document.createElement('canvas').getContext('webgl');
                   const i = gl.getExtension('WEBGL_debug_renderer_info');
                   return gl.getParameter(i ? i.UNMASKED_RENDERER_WEBGL : gl.RENDERER); }"""
            )
            playing = page.locator("#turntable-play").get_attribute("aria-pressed") == "true"
            if playing != args.playing:
                page.keyboard.press("t")
            tool.zoom_on(page, 225, 130, 2.0)
            ann = tool.get_json(base, "api/images/1")
            pins = [p for s in ann["suggestions"] for p in s["pins"]]
            total, put, mesh = [], [], []
            for n, pin in enumerate(pins[: args.drags]):
                a = tool.to_client(page, pin["x"], pin["y"])
                b = tool.to_client(page, pin["x"] + 3, pin["y"] + 2)
                page.evaluate("() => performance.clearResourceTimings()")
                page.mouse.move(*a)
                page.mouse.down()
                page.mouse.move(*b, steps=3)
                t0 = time.perf_counter()
                page.mouse.up()
                page.evaluate(
                    "() => window.dad3d.idle().then(() => new Promise(r => "
                    "requestAnimationFrame(() => r())))"
                )
                dt = time.perf_counter() - t0
                timings = page.evaluate(
                    "() => performance.getEntriesByType('resource').map(e => [e.name, e.duration])"
                )
                if n == 0:
                    continue  # the first: caches, JIT
                total.append(1000 * dt)
                put += [d for name, d in timings if "/pins" in name]
                mesh += [d for name, d in timings if "/mesh" in name]
            browser.close()
    load1 = os.getloadavg()

    def line(label: str, xs: list[float]) -> str:
        if not xs:
            return f"{label}: none"
        med = statistics.median(xs)
        return f"{label}: median {med:.0f} ms ({min(xs):.0f}-{max(xs):.0f}), n={len(xs)}"

    print(
        f"{time.strftime('%Y-%m-%d %H:%M')}; Chromium WebGL renderer {renderer!r}; 360-degree "
        f"view {'playing' if args.playing else 'paused'}; load average {load0[0]:.2f} before, "
        f"{load1[0]:.2f} after"
    )
    print(line("pin drop to the new fit drawn", total))
    print(line("  PUT pins (the fit on the server)", put))
    print(line("  GET mesh", mesh))


if __name__ == "__main__":
    main()
