// The 2D image canvas: the photo, the projected mesh, landmarks, suggestions and
// pins, with zoom / pan and the mouse gestures that place and move pins.
//
// Image pixels are continuous coordinates (x right, y down, origin at the
// top-left corner of the image), as in the API. The view maps them to canvas CSS
// pixels by `screen = image * scale + offset`.

import { meshPoint, nearestVertex, pickProjected } from "./geometry.js";
import { openSuggestions } from "./pins.js";

const HIT_RADIUS = 8; // CSS px: how near a marker a press must be to grab it
const DRAG_SLOP = 3; // CSS px of travel before a press becomes a drag
const SNAP_RADIUS = 10; // CSS px: nearest-vertex fallback off the triangles

// The 68-point contour groups (iBUG order): [first, last, closed].
const LANDMARK_GROUPS = [
  [0, 16, false],
  [17, 21, false],
  [22, 26, false],
  [27, 30, false],
  [31, 35, false],
  [36, 41, true],
  [42, 47, true],
  [48, 59, true],
  [60, 67, true],
];

const COLORS = {
  wire: "rgba(80, 220, 255, 0.35)",
  landmark: "#ffb020",
  keypoint: "#ff5cf0",
  pin: "#33e07a",
  pinSelected: "#ffe14d",
  residual: "#ff4d4d",
  suggestion: "#9fd8ff",
  point68: "#ffb020",
};

export class ImageView {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {object} handlers  what a gesture asks for (the app does it):
   *   addPin(pin), movePin(index, x, y), removePin(index), select(index),
   *   acceptSuggestion(pin), placePending(x, y), setPoint(index, [x, y] | null)
   */
  constructor(canvas, handlers) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.h = handlers;
    this.image = null;
    this.scale = 1;
    this.offset = [0, 0];
    this.show = { wireframe: true, landmarks: true, keypoints: false };
    this.scene = { mode: "pins", pins: [], residuals: [], suggestions: [], landmarks: null, points68: null };
    this.mesh = null; // {pixels, visible, faces}
    this.edges = null;
    this.keypointVertices = [];
    this.selected = -1;
    this.hover = null; // {kind: "pin" | "suggestion" | "point", index}
    this.drag = null;
    this.spaceHeld = false;
    this.pending = false; // a mesh point picked in 3D awaits its pixel
    this._queued = false;
    this._bindEvents();
    new ResizeObserver(() => this._resize()).observe(canvas);
  }

  // ------------------------------------------------------------ state in

  setImage(image) {
    this.image = image;
    this.fitToView();
  }

  setTopology(faces, edges, keypointVertices) {
    this.faces = faces;
    this.edges = edges;
    this.keypointVertices = keypointVertices || [];
  }

  /** @param {{pixels: Float32Array, visible: Float32Array} | null} arrays */
  setMesh(arrays) {
    this.mesh = arrays;
    this.redraw();
  }

  setScene(scene) {
    Object.assign(this.scene, scene);
    if (this.selected >= this.scene.pins.length) this.selected = -1;
    this.redraw();
  }

  setSelected(index) {
    this.selected = index;
    this.redraw();
  }

  toggle(name) {
    this.show[name] = !this.show[name];
    this.redraw();
    return this.show[name];
  }

  // ------------------------------------------------------------ coordinates

  fitToView() {
    if (!this.image) return;
    const w = this.canvas.clientWidth;
    const h = this.canvas.clientHeight;
    this.scale = Math.min(w / this.image.width, h / this.image.height) * 0.96;
    this.offset = [(w - this.image.width * this.scale) / 2, (h - this.image.height * this.scale) / 2];
    this.redraw();
  }

  toScreen(x, y) {
    return [x * this.scale + this.offset[0], y * this.scale + this.offset[1]];
  }

  toImage(sx, sy) {
    return [(sx - this.offset[0]) / this.scale, (sy - this.offset[1]) / this.scale];
  }

  /** Page (client) coordinates of an image pixel: for tests and hooks. */
  clientOf(x, y) {
    const r = this.canvas.getBoundingClientRect();
    const [sx, sy] = this.toScreen(x, y);
    return [r.left + sx, r.top + sy];
  }

  _local(e) {
    const r = this.canvas.getBoundingClientRect();
    return [e.clientX - r.left, e.clientY - r.top];
  }

  _resize() {
    const dpr = window.devicePixelRatio || 1;
    const hadSize = this.canvas.width > 1;
    this.canvas.width = Math.max(1, Math.round(this.canvas.clientWidth * dpr));
    this.canvas.height = Math.max(1, Math.round(this.canvas.clientHeight * dpr));
    if (!hadSize) this.fitToView();
    this.redraw();
  }

  // ------------------------------------------------------------ hit tests

  _fitted(pin) {
    if (!this.mesh) return null;
    return meshPoint(pin, this.mesh.pixels, this.faces, 3);
  }

  /** The pin, suggestion or 68-point whose marker is under a CSS point: the nearest one
   * within HIT_RADIUS (pins before suggestions), never merely the last one drawn. */
  _hit(sx, sy) {
    const dist = (x, y) => Math.hypot(...this.toScreen(x, y).map((v, k) => v - [sx, sy][k]));
    const nearest = (items) => {
      let best = -1;
      let bestD = HIT_RADIUS;
      items.forEach((p, i) => {
        if (!p) return;
        const d = dist(p.x ?? p[0], p.y ?? p[1]);
        if (d <= bestD) [best, bestD] = [i, d];
      });
      return best;
    };
    if (this.scene.mode === "points68") {
      const i = nearest(this.scene.points68 || []);
      return i < 0 ? null : { kind: "point", index: i };
    }
    const pin = nearest(this.scene.pins);
    if (pin >= 0) return { kind: "pin", index: pin };
    const suggestions = this._openSuggestions();
    const s = nearest(suggestions);
    return s < 0 ? null : { kind: "suggestion", index: s, pin: suggestions[s] };
  }

  /** The suggestions not yet accepted as pins (matched by their mesh point). */
  _openSuggestions() {
    return openSuggestions(this.scene.suggestions || [], this.scene.pins);
  }

  /** The mesh point under an image pixel: the front-most visible triangle, else the nearest visible vertex. */
  _meshPointAt(x, y) {
    if (!this.mesh) return null;
    const { pixels, visible } = this.mesh;
    const tri = pickProjected(x, y, pixels, this.faces, visible);
    if (tri) return tri;
    const v = nearestVertex(x, y, pixels, visible, SNAP_RADIUS / this.scale);
    return v >= 0 ? { vertex: v } : null;
  }

  // ------------------------------------------------------------ gestures

  _bindEvents() {
    const c = this.canvas;
    c.addEventListener("pointerdown", (e) => this._down(e));
    c.addEventListener("pointermove", (e) => this._move(e));
    c.addEventListener("pointerup", (e) => this._up(e));
    c.addEventListener("pointercancel", () => {
      this.drag = null;
      this.redraw();
    });
    c.addEventListener("contextmenu", (e) => e.preventDefault()); // right button is ours
    c.addEventListener("wheel", (e) => this._wheel(e), { passive: false });
  }

  _down(e) {
    const [sx, sy] = this._local(e);
    const [x, y] = this.toImage(sx, sy);
    this.canvas.setPointerCapture(e.pointerId);
    const base = { startS: [sx, sy], lastS: [sx, sy], moved: false, button: e.button };
    if (e.button === 1 || e.button === 2 || (e.button === 0 && this.spaceHeld)) {
      this.drag = { ...base, kind: "pan", hit: e.button === 2 ? this._hit(sx, sy) : null };
      return;
    }
    if (e.button !== 0) return;
    if (this.scene.mode === "points68") {
      this.drag = { ...base, ...this._downPoints68(sx, sy, x, y) };
      return;
    }
    if (this.pending) {
      this.drag = { ...base, kind: "pending", to: [x, y] };
      return;
    }
    const hit = this._hit(sx, sy);
    if (hit && hit.kind === "pin") {
      this.selected = hit.index;
      this.h.select(hit.index);
      this.drag = { ...base, kind: "pin", index: hit.index, to: [x, y] };
    } else if (hit && hit.kind === "suggestion") {
      // a suggestion pressed: accepted on release, where it was dropped (one gesture, one fit)
      this.drag = { ...base, kind: "suggestion", pin: hit.pin, from: [hit.pin.x, hit.pin.y], to: [x, y] };
    } else {
      const point = this._meshPointAt(x, y);
      if (point) {
        // Grabbing the mesh: the pin's mesh point is where the press landed.
        const from = meshPoint(point, this.mesh.pixels, this.faces, 3);
        this.drag = { ...base, kind: "new", point, from: [from[0], from[1]], to: [x, y] };
      } else {
        this.drag = { ...base, kind: "pan" }; // left-drag on the bare photo pans too
        if (this.selected >= 0) {
          this.selected = -1;
          this.h.select(-1);
        }
      }
    }
    this.redraw();
  }

  _downPoints68(sx, sy, x, y) {
    const hit = this._hit(sx, sy);
    if (hit) return { kind: "point68", index: hit.index, to: [x, y] };
    const pts = this.scene.points68 || new Array(68).fill(null);
    const next = pts.findIndex((p) => !p);
    if (next < 0) return { kind: "pan" }; // all 68 placed: only moves remain
    return { kind: "point68", index: next, to: [x, y], created: true };
  }

  _move(e) {
    const [sx, sy] = this._local(e);
    const d = this.drag;
    if (!d) {
      const hover = this._hit(sx, sy);
      if (JSON.stringify(hover) !== JSON.stringify(this.hover)) {
        this.hover = hover;
        this.redraw();
      }
      this.canvas.style.cursor = this.spaceHeld ? "grab" : hover ? "pointer" : this.pending ? "crosshair" : "default";
      return;
    }
    if (Math.hypot(sx - d.startS[0], sy - d.startS[1]) > DRAG_SLOP) d.moved = true;
    if (d.kind === "pan") {
      this.offset[0] += sx - d.lastS[0];
      this.offset[1] += sy - d.lastS[1];
    } else if (d.to) {
      d.to = this.toImage(sx, sy);
    }
    d.lastS = [sx, sy];
    this.redraw();
  }

  _up(e) {
    const d = this.drag;
    this.drag = null;
    if (!d) return;
    const [x, y] = d.to || [0, 0];
    switch (d.kind) {
      case "pan":
        // A right click that did not travel removes what it was on.
        if (d.button === 2 && !d.moved && d.hit) {
          if (d.hit.kind === "pin") this.h.removePin(d.hit.index);
          if (d.hit.kind === "point") this.h.setPoint(d.hit.index, null);
        }
        break;
      case "pin":
        if (d.moved) this.h.movePin(d.index, x, y);
        break;
      case "new":
        // A press without travel is no pin: it would only hold the mesh where it is.
        if (d.moved) this.h.addPin({ ...d.point, x, y });
        break;
      case "suggestion":
        this.h.acceptSuggestion(d.moved ? { ...d.pin, x, y } : d.pin);
        break;
      case "pending":
        this.h.placePending(x, y);
        break;
      case "point68":
        if (d.moved || d.created) this.h.setPoint(d.index, [x, y]);
        break;
    }
    this.redraw();
    this._move(e); // refresh the hover state
  }

  _wheel(e) {
    e.preventDefault();
    const [sx, sy] = this._local(e);
    const [x, y] = this.toImage(sx, sy);
    this.scale = Math.max(0.02, Math.min(64, this.scale * Math.exp(-e.deltaY * 0.0015)));
    // Zoom about the cursor: the pixel under it stays under it.
    this.offset = [sx - x * this.scale, sy - y * this.scale];
    this.redraw();
  }

  // ------------------------------------------------------------ drawing

  /** Coalesce redraws into one per animation frame. */
  redraw() {
    if (this._queued) return;
    this._queued = true;
    requestAnimationFrame(() => {
      this._queued = false;
      this.draw();
    });
  }

  draw() {
    const ctx = this.ctx;
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#1b1d21";
    ctx.fillRect(0, 0, this.canvas.width, this.canvas.height);
    if (!this.image) return;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.imageSmoothingEnabled = this.scale < 8; // big zoom: see the pixels
    ctx.drawImage(this.image, this.offset[0], this.offset[1], this.image.width * this.scale, this.image.height * this.scale);
    if (this.show.wireframe) this._drawWireframe();
    if (this.scene.mode === "points68") {
      this._drawPoints68();
    } else {
      if (this.show.keypoints) this._drawKeypoints();
      for (const c of this.scene.compare || []) this._drawLandmarks(c.points, c.color, 2.5);
      if (this.show.landmarks && this.scene.landmarks) this._drawLandmarks(this.scene.landmarks, COLORS.landmark, 2.5);
      this._drawSuggestions();
      this._drawPins();
      this._drawDraft();
    }
  }

  _drawWireframe() {
    if (!this.mesh || !this.edges) return;
    const { pixels, visible } = this.mesh;
    const ctx = this.ctx;
    const s = this.scale;
    const [ox, oy] = this.offset;
    ctx.beginPath();
    for (let i = 0; i < this.edges.length; i += 2) {
      const a = this.edges[i];
      const b = this.edges[i + 1];
      if (!(visible[a] && visible[b])) continue; // the hidden side would only clutter
      ctx.moveTo(pixels[a * 3] * s + ox, pixels[a * 3 + 1] * s + oy);
      ctx.lineTo(pixels[b * 3] * s + ox, pixels[b * 3 + 1] * s + oy);
    }
    ctx.strokeStyle = COLORS.wire;
    ctx.lineWidth = 0.6;
    ctx.stroke();
  }

  _dot(x, y, r, fill, stroke) {
    const ctx = this.ctx;
    const [sx, sy] = this.toScreen(x, y);
    ctx.beginPath();
    ctx.arc(sx, sy, r, 0, 2 * Math.PI);
    if (fill) {
      ctx.fillStyle = fill;
      ctx.fill();
    }
    if (stroke) {
      ctx.strokeStyle = stroke;
      ctx.stroke();
    }
  }

  _drawLandmarks(points, color, r) {
    const ctx = this.ctx;
    ctx.lineWidth = 1;
    ctx.strokeStyle = color;
    ctx.globalAlpha = 0.7;
    for (const [first, last, closed] of LANDMARK_GROUPS) {
      ctx.beginPath();
      let started = false;
      let complete = true;
      for (let i = first; i <= last; i++) {
        const p = points[i];
        if (!p) {
          started = complete = false; // a missing point breaks the contour
          continue;
        }
        const [sx, sy] = this.toScreen(p[0], p[1]);
        started ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy);
        started = true;
      }
      if (closed && complete) ctx.closePath();
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
    for (const p of points) if (p) this._dot(p[0], p[1], r, color, null);
  }

  _drawKeypoints() {
    if (!this.mesh) return;
    const { pixels, visible } = this.mesh;
    for (const v of this.keypointVertices) {
      this.ctx.globalAlpha = visible[v] ? 1 : 0.3;
      this._dot(pixels[v * 3], pixels[v * 3 + 1], 1.8, COLORS.keypoint, null);
    }
    this.ctx.globalAlpha = 1;
  }

  _drawSuggestions() {
    this.ctx.lineWidth = 1.5;
    for (const s of this._openSuggestions()) this._dot(s.x, s.y, 5, null, COLORS.suggestion);
  }

  _drawPins() {
    const ctx = this.ctx;
    const { pins, residuals } = this.scene;
    pins.forEach((pin, i) => {
      const fitted = this.drag && this.drag.kind === "pin" && this.drag.index === i ? null : this._fitted(pin);
      const target = this.drag && this.drag.kind === "pin" && this.drag.index === i ? this.drag.to : [pin.x, pin.y];
      if (fitted) {
        // The residual: from the target pixel to where the fit puts the pin's mesh point.
        const [ax, ay] = this.toScreen(target[0], target[1]);
        const [bx, by] = this.toScreen(fitted[0], fitted[1]);
        ctx.beginPath();
        ctx.moveTo(ax, ay);
        ctx.lineTo(bx, by);
        ctx.strokeStyle = COLORS.residual;
        ctx.lineWidth = 1.5;
        ctx.stroke();
        this._dot(fitted[0], fitted[1], 2, COLORS.residual, null);
      }
      ctx.lineWidth = 1.5;
      const selected = i === this.selected;
      // Smaller markers when zoomed out, so that dense pins stay apart.
      const r = Math.min(5, Math.max(3, 2.2 * this.scale));
      this._dot(target[0], target[1], selected ? r + 1.5 : r, selected ? COLORS.pinSelected : COLORS.pin, "#000");
    });
    const h = this.hover;
    if (h && h.kind === "pin" && pins[h.index] && !this.drag) {
      const r = residuals && residuals[h.index];
      const text = `pin ${h.index + 1}` + (Number.isFinite(r) ? ` · ${r.toFixed(2)} px` : "");
      this._label(pins[h.index].x, pins[h.index].y, text);
    }
  }

  _label(x, y, text) {
    const ctx = this.ctx;
    const [sx, sy] = this.toScreen(x, y);
    ctx.font = "12px system-ui, sans-serif";
    const w = ctx.measureText(text).width + 10;
    ctx.fillStyle = "rgba(0, 0, 0, 0.75)";
    ctx.fillRect(sx + 10, sy - 24, w, 18);
    ctx.fillStyle = "#fff";
    ctx.fillText(text, sx + 15, sy - 11);
  }

  /** The gesture in progress: a mesh point dragged toward its pixel. */
  _drawDraft() {
    const d = this.drag;
    if (!d || (d.kind !== "new" && d.kind !== "suggestion") || !d.moved) return;
    const ctx = this.ctx;
    const [ax, ay] = this.toScreen(d.from[0], d.from[1]);
    const [bx, by] = this.toScreen(d.to[0], d.to[1]);
    ctx.setLineDash([4, 3]);
    ctx.beginPath();
    ctx.moveTo(ax, ay);
    ctx.lineTo(bx, by);
    ctx.strokeStyle = COLORS.pinSelected;
    ctx.lineWidth = 1.5;
    ctx.stroke();
    ctx.setLineDash([]);
    this._dot(d.from[0], d.from[1], 3, COLORS.pinSelected, null);
    this._dot(d.to[0], d.to[1], 5, COLORS.pin, "#000");
  }

  _drawPoints68() {
    const pts = (this.scene.points68 || new Array(68).fill(null)).slice();
    const d = this.drag;
    if (d && d.kind === "point68") pts[d.index] = d.to;
    this._drawLandmarks(pts, COLORS.point68, 3.5);
    const ctx = this.ctx;
    ctx.font = "10px system-ui, sans-serif";
    ctx.fillStyle = "#fff";
    pts.forEach((p, i) => {
      if (!p) return;
      const [sx, sy] = this.toScreen(p[0], p[1]);
      ctx.fillText(String(i), sx + 4, sy - 4);
    });
  }
}
