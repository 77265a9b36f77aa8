// The two 3D views: the textured fit (orbit, click to pick a mesh point) and the
// 360-degree turntable of the untextured shaded mesh.
//
// The server gives vertices in the vision camera frame (x right, y down, z
// forward, metres). WebGL's camera looks down -z with y up, so the textured
// view shows F X (F = diag(1, -1, -1)): at rest it sees the head as the photo's
// camera did. The turntable shows R^T (X - c), the head in its own model frame
// (y up, z out of the face), upright whatever the pose, turning about its y.

import { MeshRenderer } from "./gl.js";
import {
  invert,
  meshPoint,
  multiply,
  perspective,
  pickRay,
  rotationX,
  rotationY,
  transform4,
  translation,
  vertexNormals,
} from "./geometry.js";

const CLICK_SLOP = 4; // pointer travel (CSS px) below which a drag is a click

function centroid(positions, visible) {
  const c = [0, 0, 0];
  let n = 0;
  for (let v = 0; v < positions.length / 3; v++) {
    if (visible && !visible[v]) continue;
    for (let k = 0; k < 3; k++) c[k] += positions[v * 3 + k];
    n++;
  }
  return n ? c.map((s) => s / n) : centroid(positions, null);
}

function radius(positions, c) {
  let r = 0;
  for (let i = 0; i < positions.length; i += 3) {
    r = Math.max(r, Math.hypot(positions[i] - c[0], positions[i + 1] - c[1], positions[i + 2] - c[2]));
  }
  return r || 1;
}

function visiblePart(positions, visible) {
  const out = [];
  for (let v = 0; v < visible.length; v++) if (visible[v]) out.push(positions[v * 3], positions[v * 3 + 1], positions[v * 3 + 2]);
  return out.length ? Float32Array.from(out) : positions;
}

/**
 * The vertical field of view that shows a sphere of `radius` at `dist` whole,
 * with a margin, in a viewport of `aspect` (width / height) either way round.
 */
function fieldOfView(radius, dist, aspect) {
  const half = Math.atan((1.1 * radius) / dist);
  return aspect >= 1 ? 2 * half : 2 * Math.atan(Math.tan(half) / aspect);
}

/** Pointer handling shared by both views: drag deltas, and clicks without travel. */
function trackPointer(canvas, { onDrag, onClick, onWheel }) {
  let start = null;
  canvas.addEventListener("pointerdown", (e) => {
    if (e.button !== 0) return;
    start = { x: e.clientX, y: e.clientY, lastX: e.clientX, lastY: e.clientY, moved: false };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!start) return;
    if (Math.hypot(e.clientX - start.x, e.clientY - start.y) > CLICK_SLOP) start.moved = true;
    if (start.moved) onDrag(e.clientX - start.lastX, e.clientY - start.lastY);
    start.lastX = e.clientX;
    start.lastY = e.clientY;
  });
  canvas.addEventListener("pointerup", (e) => {
    if (start && !start.moved && onClick) onClick(e);
    start = null;
  });
  canvas.addEventListener("pointercancel", () => (start = null));
  if (onWheel) {
    canvas.addEventListener(
      "wheel",
      (e) => {
        e.preventDefault();
        onWheel(e.deltaY);
      },
      { passive: false },
    );
  }
}

/** Flatten the server's mesh once into typed arrays both views use. */
export function meshArrays(mesh, faces, width, height) {
  const V = mesh.vertices_camera.length;
  const camera = new Float32Array(V * 3);
  const pixels = new Float32Array(V * 3);
  const uvs = new Float32Array(V * 2);
  const visible = new Float32Array(V);
  for (let v = 0; v < V; v++) {
    const X = mesh.vertices_camera[v];
    const p = mesh.vertices_px[v];
    camera.set(X, v * 3);
    pixels.set(p, v * 3);
    // The photo projected through the fit: a vertex's texel is its own pixel.
    uvs[v * 2] = p[0] / width;
    uvs[v * 2 + 1] = p[1] / height;
    visible[v] = mesh.visible[v] ? 1 : 0;
  }
  return { camera, pixels, uvs, visible, faces };
}

// ------------------------------------------------------------ textured view

export class TexturedView {
  /**
   * @param {HTMLCanvasElement} canvas   the WebGL canvas
   * @param {HTMLCanvasElement} overlay  a 2D canvas on top (pins, the picked point)
   * @param {(point: {face: number, bary: number[]}) => void} onPick
   */
  constructor(canvas, overlay, onPick) {
    this.canvas = canvas;
    this.overlay = overlay;
    this.renderer = new MeshRenderer(canvas);
    this.onPick = onPick;
    this.yaw = 0;
    this.pitch = 0;
    this.zoom = 1;
    this.world = null; // F X, Float32Array
    this.markers = []; // [{point, color}]
    trackPointer(canvas, {
      onDrag: (dx, dy) => {
        this.yaw += dx * 0.01;
        this.pitch = Math.max(-1.5, Math.min(1.5, this.pitch + dy * 0.01));
        this.render();
      },
      onClick: (e) => this._pick(e),
      onWheel: (dy) => {
        this.zoom = Math.max(0.3, Math.min(6, this.zoom * Math.exp(-dy * 0.001)));
        this.render();
      },
    });
    canvas.addEventListener("dblclick", () => this.resetView());
    new ResizeObserver(() => this.render()).observe(canvas);
  }

  resetView() {
    this.yaw = this.pitch = 0;
    this.zoom = 1;
    this.render();
  }

  setImage(image) {
    this.renderer.setTexture(image);
  }

  /** @param {ReturnType<typeof meshArrays>} arrays */
  setMesh(arrays) {
    const { camera, faces } = arrays;
    const world = new Float32Array(camera.length);
    for (let i = 0; i < camera.length; i += 3) {
      world[i] = camera[i];
      world[i + 1] = -camera[i + 1];
      world[i + 2] = -camera[i + 2];
    }
    this.world = world;
    this.faces = faces;
    this.visible = arrays.visible;
    // Frame what the camera saw (the textured part), not the whole head.
    this.center = centroid(world, arrays.visible);
    this.radius = radius(visiblePart(world, arrays.visible), this.center);
    this.renderer.setMesh({
      positions: world,
      normals: vertexNormals(world, faces),
      uvs: arrays.uvs,
      visible: arrays.visible,
      faces,
    });
    this.render();
  }

  /** Mesh points to mark on the view (the pins, the point picked for a new pin). */
  setMarkers(markers) {
    this.markers = markers;
    this.drawOverlay();
  }

  _matrices() {
    const aspect = this.renderer.resize();
    // At rest the eye sits where the photo's camera was, looking at the head
    // (kept outside the head should the fit be degenerate).
    const dist = Math.max(Math.hypot(...this.center), 2 * this.radius);
    const view = multiply(
      translation(0, 0, -dist),
      multiply(multiply(rotationX(this.pitch), rotationY(this.yaw)), translation(-this.center[0], -this.center[1], -this.center[2])),
    );
    const fovy = fieldOfView(this.radius, dist, aspect) / this.zoom;
    const proj = perspective(Math.min(fovy, 2.8), aspect, Math.max(dist * 0.05, 1e-3), dist + 10 * this.radius);
    return { view, proj, pv: multiply(proj, view) };
  }

  render() {
    if (!this.world) return;
    const { view, proj } = this._matrices();
    this.renderer.draw({ view, proj, textured: true, holes: true });
    this.drawOverlay();
  }

  /** CSS pixels (relative to the canvas) of a world point, or null behind the eye. */
  _toCanvas(pv, p) {
    const c = transform4(pv, p[0], p[1], p[2]);
    if (c[3] <= 0) return null;
    return [((c[0] / c[3] + 1) / 2) * this.canvas.clientWidth, ((1 - c[1] / c[3]) / 2) * this.canvas.clientHeight];
  }

  /** Client (page) coordinates of a mesh point: for tests and the tool's hooks. */
  clientOf(point) {
    if (!this.world) return null;
    const q = this._toCanvas(this._matrices().pv, meshPoint(point, this.world, this.faces));
    if (!q) return null;
    const r = this.canvas.getBoundingClientRect();
    return [r.left + q[0], r.top + q[1]];
  }

  drawOverlay() {
    const o = this.overlay;
    const dpr = window.devicePixelRatio || 1;
    o.width = Math.round(o.clientWidth * dpr);
    o.height = Math.round(o.clientHeight * dpr);
    const ctx = o.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, o.clientWidth, o.clientHeight);
    if (!this.world) return;
    const { pv } = this._matrices();
    for (const { point, color, size = 3.5 } of this.markers) {
      const q = this._toCanvas(pv, meshPoint(point, this.world, this.faces));
      if (!q) continue;
      ctx.beginPath();
      ctx.arc(q[0], q[1], size, 0, 2 * Math.PI);
      ctx.fillStyle = color;
      ctx.fill();
      ctx.lineWidth = 1.5;
      ctx.strokeStyle = "#000";
      ctx.stroke();
    }
  }

  _pick(e) {
    if (!this.world) return;
    const r = this.canvas.getBoundingClientRect();
    const nx = ((e.clientX - r.left) / r.width) * 2 - 1;
    const ny = 1 - ((e.clientY - r.top) / r.height) * 2;
    const inv = invert(this._matrices().pv);
    if (!inv) return;
    // The click's ray: its points on the near and far planes, back in world space.
    const a = transform4(inv, nx, ny, -1);
    const b = transform4(inv, nx, ny, 1);
    const near = [a[0] / a[3], a[1] / a[3], a[2] / a[3]];
    const far = [b[0] / b[3], b[1] / b[3], b[2] / b[3]];
    const dir = [far[0] - near[0], far[1] - near[1], far[2] - near[2]];
    const hit = pickRay(near, dir, this.world, this.faces, this.visible);
    if (hit) this.onPick({ face: hit.face, bary: hit.bary });
  }
}

// ------------------------------------------------------------ turntable

export class TurntableView {
  /** @param {HTMLCanvasElement} canvas */
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new MeshRenderer(canvas);
    this.angle = 0;
    // paused by default without a GPU: on software WebGL its frames cost the main thread
    // what a pin's fit needs to show (t plays it)
    this.playing = !this.renderer.software;
    this.model = null;
    this.period = 8000; // ms per turn
    this._last = null;
    this.onPlayingChange = () => {};
    // Dragging scrubs the angle (and pauses, so the scrubbed view stays).
    trackPointer(canvas, {
      onDrag: (dx) => {
        this.setPlaying(false);
        this.angle += dx * 0.01;
        this.render();
      },
    });
    new ResizeObserver(() => this.render()).observe(canvas);
    this.onScreen = true;
    new IntersectionObserver(([entry]) => {
      this.onScreen = entry.isIntersecting;
      this._last = null; // no jump for the time spent out of sight
    }).observe(canvas);
    requestAnimationFrame((t) => this._tick(t));
  }

  /**
   * @param {ReturnType<typeof meshArrays>} arrays
   * @param {number[][] | null} rotation  the fit's vision-frame rotation (3x3)
   */
  setMesh(arrays, rotation) {
    const { camera, faces } = arrays;
    const c = centroid(camera, null);
    // Without a rotation, F turns the vision frame back to a y-up one.
    const R = rotation || [
      [1, 0, 0],
      [0, -1, 0],
      [0, 0, -1],
    ];
    const model = new Float32Array(camera.length);
    for (let i = 0; i < camera.length; i += 3) {
      const d = [camera[i] - c[0], camera[i + 1] - c[1], camera[i + 2] - c[2]];
      for (let k = 0; k < 3; k++) model[i + k] = R[0][k] * d[0] + R[1][k] * d[1] + R[2][k] * d[2]; // R^T d
    }
    this.model = model;
    this.radius = radius(model, [0, 0, 0]);
    this.renderer.setMesh({ positions: model, normals: vertexNormals(model, faces), faces });
    this.render();
  }

  setPlaying(playing) {
    if (this.playing === playing) return;
    this.playing = playing;
    this._last = null;
    this.onPlayingChange(playing);
  }

  toggle() {
    this.setPlaying(!this.playing);
  }

  _tick(t) {
    // At most 30 frames a second, and none while scrolled out of sight: with
    // software WebGL (no GPU) every frame costs the page's main thread.
    if (this.playing && this.model && this.onScreen && (this._last === null || t - this._last >= 33)) {
      if (this._last !== null) this.angle += ((t - this._last) / this.period) * 2 * Math.PI;
      this._last = t;
      this.render();
    }
    requestAnimationFrame((time) => this._tick(time));
  }

  render() {
    if (!this.model) return;
    const aspect = this.renderer.resize();
    const dist = 3 * this.radius;
    const view = multiply(translation(0, 0, -dist), multiply(rotationX(0.12), rotationY(this.angle)));
    const proj = perspective(fieldOfView(this.radius, dist, aspect), aspect, dist * 0.1, dist * 3);
    this.renderer.draw({ view, proj, textured: false, holes: false });
  }
}
