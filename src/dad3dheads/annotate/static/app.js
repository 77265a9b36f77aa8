// The annotation tool's controller: loads images and annotations, turns the
// views' gestures into edits, sends every edit to the server in order, and
// redraws everything from the server's answer (the re-fitted head).
//
// Edits run one at a time through a queue so that each carries the version the
// previous one produced (the server answers 409 to a stale base_version). Pin
// and 68-point edits change the local list at once (the canvas follows the
// mouse) and are coalesced: while a fit is running, further gestures are sent
// together as the next PUT.

import { ApiError, createApi } from "./api.js";
import { meshPoint, uniqueEdges } from "./geometry.js";
import {
  buildAttributesForm,
  clearMessage,
  renderImageList,
  renderPinList,
  renderStatus,
  showMessage,
  writeAttributes,
} from "./panels.js";
import { bindKeyboard } from "./keys.js";
import { cleanPin, openSuggestions, suggestedPins } from "./pins.js";
import { ImageView } from "./view2d.js";
import { TexturedView, TurntableView, meshArrays } from "./view3d.js";

const $ = (id) => document.getElementById(id);
const STORE = { annotator: "dad3d.annotator", token: "dad3d.token" };
const track = new URLSearchParams(location.search).get("track") || "main";

const state = {
  info: null,
  faces: null, // Uint32Array (F*3)
  keypoints: [], // the 191 keypoint vertices, when the server offers them
  landmarks68: null, // the 68 landmarks' embedding in the mesh
  images: [],
  imageId: null,
  image: null, // ImageBitmap of the photo
  current: null, // the annotation object, as the server last sent it
  arrays: null, // the current fit's mesh as typed arrays
  pins: [], // the local pin list (ahead of `current` while a PUT is queued)
  points: new Array(68).fill(null), // the local 68-point list
  selected: -1,
  pending: null, // a mesh point picked in the 3D view, waiting for its pixel
  mode: "pins",
};

const api = createApi({
  annotator: () => $("annotator").value.trim(),
  token: () => $("token").value.trim(),
  track,
  onReachable: () => clearMessage("unreachable"),
});

// ------------------------------------------------------------ the edit queue

let tail = Promise.resolve();
let busy = 0;
const queued = { pins: false, points: false };

function setBusy(delta) {
  busy += delta;
  $("busy").textContent = busy ? "fitting…" : "";
  document.body.dataset.busy = String(busy);
}

/** Run `job` after every earlier one; errors are reported, never thrown. */
function enqueue(job) {
  setBusy(1);
  tail = tail
    .then(job)
    .catch(onError)
    .finally(() => setBusy(-1));
  return tail;
}

/** Resolves once every queued edit has been answered. */
async function idle() {
  while (busy) await tail;
}

/** Every edit is signed: without a name in the Annotator field nothing is sent (the
 * server refuses it too); the field is shown, focused and named in the status bar, and
 * the server's state is put back on screen. */
function signed() {
  if ($("annotator").value.trim()) return true;
  showMessage("Type your name in the Annotator field first: every edit is signed with it.", {
    error: true,
    kind: "unsigned",
  });
  $("annotator").focus();
  if (state.current) applyAnnotation(state.current, { force: true }).catch(onError);
  return false;
}

/** An edit of the current image: `send(version)` returns the new annotation. */
function edit(send) {
  const id = state.imageId;
  if (!signed()) return Promise.resolve();
  return enqueue(async () => {
    if (!state.current || state.current.id !== id) return; // the image was left meanwhile
    const ann = await send(id, state.current.version);
    if (id === state.imageId) await applyAnnotation(ann);
  });
}

/** Queue a PUT of the whole local list (pins or points), once per batch of gestures. */
function queueList(kind) {
  if (queued[kind]) return;
  if (!signed()) return;
  queued[kind] = true;
  edit((id, version) => {
    queued[kind] = false; // gestures from now on need a new PUT
    return kind === "pins"
      ? api.putPins(id, state.pins.map(cleanPin), version)
      : api.putPoints(id, state.points, version);
  });
}

/** Report a failed request (never throws: it ends every promise chain). */
async function onError(err) {
  try {
    await handleError(err);
  } catch (again) {
    showMessage(`Error: ${again.message}`, { error: true });
  }
}

async function handleError(err) {
  if (!(err instanceof ApiError)) {
    showMessage(`Error: ${err.message}`, { error: true });
    console.warn(err); // a bug of ours: keep the trace for the console
    return;
  }
  if (err.status === 401) {
    $("token-field").hidden = false;
    showMessage("This server needs an access token: type it in the Token field.", { error: true });
    return;
  }
  if (err.status === 0) {
    // nothing reached the server: nothing was saved; cleared when it answers again
    showMessage(`Not saved: ${err.message}. Your last change will be sent again with the next one.`, {
      error: true,
      kind: "unreachable",
    });
    return;
  }
  if (state.imageId === null) {
    showMessage(`Error ${err.status}: ${err.message}`, { error: true });
    return;
  }
  // 409 (a stale version: someone else edited, or nothing to undo) or a refused
  // edit (422): show the server's state again, so nothing unsaved is on screen.
  queued.pins = queued.points = false;
  const ann = await api.annotation(state.imageId);
  await applyAnnotation(ann, { force: true });
  const text =
    err.status === 409
      ? `Not saved: this image was changed elsewhere. Its version ${ann.version} is shown now; redo your change if it is still needed.`
      : `Not saved (${err.status}): ${err.message}`;
  showMessage(text, { error: true, detail: err.message });
}

// ------------------------------------------------------------ applying state

/** Take the server's annotation: local lists, panels, then the fit's mesh. */
async function applyAnnotation(ann, { force = false } = {}) {
  if (ann.id !== state.imageId) return; // an answer about an image no longer shown
  const fitChanged = force || !state.current || JSON.stringify(state.current.fit) !== JSON.stringify(ann.fit);
  state.current = ann;
  if (force || !queued.pins) state.pins = (ann.pins || []).map((p) => ({ ...p }));
  if (force || !queued.points) state.points = ann.points_68 ? ann.points_68.map((p) => (p ? [...p] : null)) : new Array(68).fill(null);
  const entry = state.images.find((im) => im.id === ann.id);
  const listStale = !entry || entry.status !== ann.status || listShows !== state.imageId;
  if (entry) Object.assign(entry, { status: ann.status, version: ann.version });
  renderStatus($("status"), ann.status);
  // The server says whether there is anything to undo / redo (absent: assume so).
  $("undo").disabled = ann.can_undo === false;
  $("redo").disabled = ann.can_redo === false;
  writeAttributes($("attributes"), ann.attributes);
  showFaces();
  if (listStale) showImageList(); // not on every edit: a project may hold thousands
  if (fitChanged) await loadMesh();
  refresh();
}

let listShows = null; // the image the sidebar last marked as current

/** The images the sidebar shows: the status filter and the name search applied. */
function shownImages() {
  const filter = $("image-filter").value;
  const words = $("image-search").value.trim().toLowerCase();
  return state.images.filter((im) => {
    const status = im.status || "todo";
    if (filter === "mine") {
      const me = (state.info && state.info.user && state.info.user.name) || $("annotator").value.trim();
      if (im.assigned_to !== me) return false;
    } else if (filter === "unfinished" ? status === "done" : filter !== "all" && status !== filter) return false;
    return !words || String(im.original_name || im.file || "").toLowerCase().includes(words);
  });
}

function showImageList() {
  const ul = $("image-list");
  const done = state.images.filter((im) => im.status === "done").length;
  $("queue-count").textContent = `${done} / ${state.images.length} done`;
  renderImageList(ul, shownImages(), state.imageId, openImage, api.thumb);
  listShows = state.imageId;
  const current = ul.querySelector("[aria-current='true']");
  if (current) current.scrollIntoView({ block: "nearest" });
}

async function loadMesh() {
  const { id, width, height } = state.current;
  let mesh = null;
  try {
    mesh = await api.mesh(id);
  } catch (err) {
    if (!(err instanceof ApiError && err.status === 404)) throw err;
  }
  if (id !== state.imageId) return; // another image was opened meanwhile
  state.arrays = mesh ? meshArrays(mesh, state.faces, width, height) : null;
  imageView.setMesh(state.arrays);
  if (state.arrays) {
    textured.setMesh(state.arrays);
    turntable.setMesh(state.arrays, state.current.fit ? state.current.fit.rotation_matrix : null);
  }
}

/** Before the first fit the mesh is the prior's: its landmarks from the embedding. */
function meshLandmarks() {
  const lm = state.landmarks68;
  if (!state.arrays || !lm) return null;
  return lm.face.map((face, i) => meshPoint({ face, bary: lm.bary[i] }, state.arrays.pixels, state.faces, 3).slice(0, 2));
}

/** Redraw everything that shows the local state. */
function refresh() {
  const fit = state.current && state.current.fit;
  // Residuals belong to the pins the server fitted: none while newer ones are unsent,
  // or when the fit is the 68-point mode's.
  const sent = JSON.stringify(state.pins.map(cleanPin)) === JSON.stringify(((state.current && state.current.pins) || []).map(cleanPin));
  const pinFit = fit && state.current.mode !== "points68" && sent ? fit : null;
  const residuals = pinFit ? pinFit.residuals_px : null;
  imageView.pending = !!state.pending;
  imageView.setSelected(state.selected);
  imageView.setScene({
    mode: state.mode,
    pins: state.pins,
    residuals,
    suggestions: suggestedPins(state.current),
    landmarks: fit ? fit.landmarks_68 : meshLandmarks(),
    points68: state.points,
    compare: compareLayers(),
  });
  textured.setMarkers([
    ...state.pins.map((p, i) => ({ point: p, color: i === state.selected ? "#ffe14d" : "#33e07a" })),
    ...(state.pending ? [{ point: state.pending, color: "#ff5cf0", size: 6 }] : []),
  ]);
  renderPinList($("pin-list"), state.pins, residuals, state.selected, { select, remove: removePin }, pinName);
  renderRms(fit, pinFit, sent);
  $("mode").value = state.mode;
  updateHint();
}

/** The fit's RMS residual, for the mode shown. */
function renderRms(fit, pinFit, sent) {
  const rms = $("rms");
  const placed = state.points.filter(Boolean).length;
  if (state.mode === "points68") {
    const pointFit = fit && state.current.mode === "points68" && placed;
    rms.textContent = pointFit ? `rms ${fit.rms_px.toFixed(2)} px · ${placed} points` : `${placed} points`;
  } else if (!state.pins.length) {
    rms.textContent = "no pins";
  } else if (!sent) {
    rms.textContent = `fitting ${state.pins.length} pins…`;
  } else {
    rms.textContent = pinFit ? `rms ${pinFit.rms_px.toFixed(2)} px · ${state.pins.length} pins` : `${state.pins.length} pins`;
  }
  rms.dataset.version = String(state.current ? state.current.version : "");
}

function updateHint() {
  let text = "";
  if (state.mode === "points68") {
    const next = state.points.findIndex((p) => !p);
    text = next < 0 ? "All 68 points placed: drag to move, right-click to remove." : `Click to place point ${next} of 0–67.`;
  } else if (state.pending) {
    text = "Mesh point picked in 3D: now click its pixel in the photo (Esc cancels).";
  } else if (!state.pins.length) {
    text = "Press on the mesh and drag it to the right pixel, or click the 3D view, then the photo. ? for help.";
  }
  $("hint").textContent = text;
}

// ------------------------------------------------------------ edits

function select(i) {
  state.selected = i;
  refresh();
}

function addPin(pin) {
  state.pins.push(pin);
  state.selected = state.pins.length - 1;
  refresh();
  queueList("pins");
}

function movePin(i, x, y) {
  Object.assign(state.pins[i], { x, y });
  refresh();
  queueList("pins");
}

function removePin(i) {
  if (i < 0 || i >= state.pins.length) return;
  state.pins.splice(i, 1);
  state.selected = -1;
  refresh();
  queueList("pins");
}

/** A suggested pin as a pin: its mesh point and pixel only. */
function acceptSuggestion(s) {
  addPin(cleanPin(s));
}

function acceptAll() {
  const open = openSuggestions(suggestedPins(state.current), state.pins);
  if (!open.length) return showMessage("No suggested pins to accept.");
  state.pins.push(...open.map(cleanPin));
  refresh();
  queueList("pins");
  showMessage(`Accepted ${open.length} suggested pins.`);
}

/** Way (a), second click: the mesh point picked in 3D goes to this pixel. */
function placePending(x, y) {
  const point = state.pending;
  state.pending = null;
  if (point) addPin({ ...point, x, y });
}

function setPoint(i, p) {
  // The fit follows one mode: the first 68-point landmark placed on a pin fit would replace
  // that fit by a fit to one point. Ask first (the pins are kept either way, back with m).
  const pins = state.pins.length;
  const placed = state.points.filter(Boolean).length;
  if (p && !placed && pins && state.current && state.current.mode !== "points68") {
    const go = window.confirm(
      `The fit follows your ${pins} pins. Placing 68-point landmarks makes it follow those ` +
        "instead (the pins are kept: m switches back). Go on?",
    );
    if (!go) {
      showMessage("Kept the pin fit: press m to go back to pins.");
      refresh();
      return;
    }
  }
  state.points[i] = p && p.map((v) => Math.round(v * 100) / 100);
  refresh();
  queueList("points");
}

function setStatus(status) {
  edit((id, v) => api.putStatus(id, status, v));
}

function setAttributes(attributes) {
  edit((id, v) => api.putAttributes(id, attributes, v));
}

function undoRedo(which) {
  if (!state.current) return;
  if (state.current[which === "undo" ? "can_undo" : "can_redo"] === false) {
    showMessage(`Nothing to ${which}.`);
    return;
  }
  edit((id, v) => (which === "undo" ? api.undo(id, v) : api.redo(id, v)));
}

function setMode(mode) {
  state.mode = mode;
  state.pending = null;
  refresh();
}

// ------------------------------------------------------------ images

let loads = 0; // the latest openImage call wins; earlier ones stop at their next await

async function openImage(id) {
  const load = ++loads;
  await idle(); // queued edits belong to the image they were made on
  const [ann, blob] = await Promise.all([api.annotation(id), api.imageFile(id)]);
  // Pixels of the photo as displayed, EXIF orientation applied: the server's too.
  const image = await createImageBitmap(blob, { imageOrientation: "from-image" });
  if (load !== loads) return;
  Object.assign(state, { imageId: id, image, current: null, pending: null, selected: -1 });
  queued.pins = queued.points = false;
  history.replaceState(null, "", `${location.pathname}${location.search}#image=${id}`);
  const entry = state.images.find((im) => im.id === id);
  $("image-name").textContent = entry ? entry.original_name || entry.file : `image ${id}`;
  state.mode = ann.mode === "points68" ? "points68" : "pins";
  imageView.setImage(image);
  textured.setImage(image);
  review.other = null;
  await applyAnnotation(ann, { force: true });
  if (review.on) await showReview();
}

/** The next image after the current one (in project order, wrapping) that is not done. */
function nextUnfinished() {
  const n = state.images.length;
  const i = state.images.findIndex((im) => im.id === state.imageId);
  for (let k = 1; k <= n; k++) {
    const im = state.images[(i + k) % n];
    if (im.status !== "done" && im.id !== state.imageId) return im;
  }
  return null;
}

function openNextUnfinished() {
  const next = nextUnfinished();
  if (next) openImage(next.id).catch(onError);
  else showMessage("Every image is done.");
}

// ------------------------------------------------------------ faces of a group photo

/** The face chooser: shown when the detector found more than one face; the suggestion's
 * face selected. */
function showFaces() {
  const s = state.current && state.current.suggestions && state.current.suggestions[0];
  const faces = (s && s.faces) || [];
  $("face-choice-field").hidden = faces.length < 2;
  if (faces.length < 2) return;
  const near = (f) => Math.hypot(f.bbox[0] - s.bbox[0], f.bbox[1] - s.bbox[1]);
  const current = s.bbox ? faces.indexOf(faces.reduce((a, b) => (near(b) < near(a) ? b : a))) : -1;
  $("face-choice").replaceChildren(
    ...faces.map((f, i) => new Option(`face ${i + 1} (${f.score.toFixed(2)})`, String(i), false, i === current)),
  );
}

/** Pre-annotate the chosen face: a new suggestion (its markers replace the old ones). */
function suggestFace(index) {
  const s = state.current && state.current.suggestions && state.current.suggestions[0];
  const face = s && s.faces && s.faces[index];
  if (!face) return;
  const id = state.imageId;
  enqueue(async () => {
    const ann = await api.suggest(id, face.bbox);
    if (id === state.imageId) await applyAnnotation(ann, { force: true });
  });
}

// ------------------------------------------------------------ review

const COMPARE = { track: "#c08cff", suggestion: "#9fd8ff" };
const review = { on: false, other: null }; // other: the compared track's annotation

/** The 68 landmarks drawn beside the fit's in reviewer mode: the compared track's and the
 * suggestion's. */
function compareLayers() {
  if (!review.on) return [];
  const layers = [];
  const fit = review.other && review.other.fit;
  if (fit && fit.landmarks_68) layers.push({ points: fit.landmarks_68, color: COMPARE.track });
  const s = state.current && state.current.suggestions && state.current.suggestions[0];
  if ($("show-suggestion").checked && s && s.landmarks_68) {
    layers.push({ points: s.landmarks_68, color: COMPARE.suggestion });
  }
  return layers;
}

function setReviewMode(on) {
  review.on = on;
  $("review-panel").hidden = !on;
  $("review-mode").setAttribute("aria-pressed", String(on));
  if (on) showReview().catch(onError);
  refresh();
}

/** The review panel of the current image: its last review, its F_Q, the tracks to compare. */
async function showReview() {
  if (!review.on || state.imageId === null) return;
  const id = state.imageId;
  const last = state.current && state.current.review;
  $("review-last").textContent = last
    ? `${last.verdict === "accept" ? "accepted" : "rejected"} by ${last.by} (version ${last.version})` +
      (last.comment ? `: ${last.comment}` : "")
    : "not reviewed yet";
  const q = await api.quality(id);
  if (id !== state.imageId) return;
  const mode = (q.modes && (q.modes[state.mode] || q.modes.pins || q.modes.points68)) || null;
  $("review-fq").textContent = mode && Number.isFinite(mode.fq) ? `F_Q ${mode.fq.toFixed(3)}` : "F_Q: one track only";
  const select = $("compare-track");
  const chosen = select.value;
  const others = (q.tracks || []).filter((t) => t !== track);
  select.replaceChildren(
    new Option("none", ""),
    ...others.map((t) => new Option(t, t, false, t === chosen)),
  );
  await loadCompared();
}

async function loadCompared() {
  const other = $("compare-track").value;
  review.other = other && state.imageId !== null ? await api.annotationIn(state.imageId, other) : null;
  refresh();
}

function submitReview(verdict) {
  const comment = $("review-comment").value.trim();
  if (verdict === "reject" && !comment) {
    showMessage("Say what to fix in the comment before rejecting.", { error: true });
    $("review-comment").focus();
    return;
  }
  edit((id, v) => api.putReview(id, verdict, comment, v));
  idle()
    .then(() => {
      $("review-comment").value = "";
      return showReview();
    })
    .catch(onError);
}

/** "Done and next" (d): mark this image done, then open the next unfinished one. */
function doneAndNext() {
  if (state.imageId === null) return;
  edit((id, v) => api.putStatus(id, "done", v));
  idle().then(openNextUnfinished).catch(onError);
}

function step(delta) {
  const i = state.images.findIndex((im) => im.id === state.imageId);
  const next = state.images[i + delta];
  if (next) openImage(next.id).catch(onError);
}

// ------------------------------------------------------------ views and keys

const imageView = new ImageView($("image-canvas"), {
  addPin,
  movePin,
  removePin,
  select,
  acceptSuggestion,
  placePending,
  setPoint,
});

const textured = new TexturedView($("textured-canvas"), $("textured-overlay"), (point) => {
  if (state.mode !== "pins") return;
  state.pending = point;
  refresh();
});

const turntable = new TurntableView($("turntable-canvas"));
turntable.onPlayingChange = (playing) => {
  const b = $("turntable-play");
  b.textContent = playing ? "pause (t)" : "play (t)";
  b.setAttribute("aria-pressed", String(playing));
  b.setAttribute("aria-label", playing ? "Pause the turntable (t)" : "Play the turntable (t)");
};

turntable.onPlayingChange(turntable.playing); // the button says what the view does

function toggleOverlay(name) {
  const on = imageView.toggle(name);
  $(`show-${name}`).checked = on;
}

function toggleHelp() {
  const d = $("help");
  d.open ? d.close() : d.showModal();
}

function bindControls() {
  bindKeyboard({
    next: () => step(1),
    previous: () => step(-1),
    toggleOverlay,
    acceptAll,
    toggleTurntable: () => turntable.toggle(),
    fitView: () => imageView.fitToView(),
    toggleMode: () => setMode(state.mode === "pins" ? "points68" : "pins"),
    doneAndNext,
    nextUnfinished: openNextUnfinished,
    toggleReview: () => setReviewMode(!review.on),
    toggleHelp,
    helpOpen: () => $("help").open,
    removeSelected: () => removePin(state.selected),
    cancel: () => {
      state.pending = null;
      state.selected = -1;
      refresh();
    },
    undo: () => undoRedo("undo"),
    redo: () => undoRedo("redo"),
    setSpace: (held) => (imageView.spaceHeld = held),
  });
  $("prev").addEventListener("click", () => step(-1));
  $("image-filter").addEventListener("change", showImageList);
  $("review-mode").addEventListener("click", () => setReviewMode(!review.on));
  $("face-choice").addEventListener("change", (e) => suggestFace(Number(e.target.value)));
  $("review-accept").addEventListener("click", () => submitReview("accept"));
  $("review-reject").addEventListener("click", () => submitReview("reject"));
  $("compare-track").addEventListener("change", () => loadCompared().catch(onError));
  $("show-suggestion").addEventListener("change", refresh);
  $("image-search").addEventListener("input", showImageList);
  $("next").addEventListener("click", () => step(1));
  $("undo").addEventListener("click", () => undoRedo("undo"));
  $("redo").addEventListener("click", () => undoRedo("redo"));
  $("status-done").addEventListener("click", () => setStatus("done"));
  $("status-review").addEventListener("click", () => setStatus("needs_review"));
  $("mode").addEventListener("change", (e) => setMode(e.target.value));
  $("accept-all").addEventListener("click", acceptAll);
  $("fit-view").addEventListener("click", () => imageView.fitToView());
  $("turntable-play").addEventListener("click", () => turntable.toggle());
  $("help-button").addEventListener("click", toggleHelp);
  for (const name of ["wireframe", "landmarks", "keypoints"]) {
    $(`show-${name}`).addEventListener("change", () => toggleOverlay(name));
  }
  buildAttributesForm($("attributes"), setAttributes);
  for (const form of [$("identity"), $("attributes")]) form.addEventListener("submit", (e) => e.preventDefault());
  // A changed select gives the keys back to the shortcuts.
  for (const select of document.querySelectorAll("select")) select.addEventListener("change", () => select.blur());
  const annotator = $("annotator");
  annotator.value = localStorage.getItem(STORE.annotator) || "";
  annotator.addEventListener("change", () => {
    localStorage.setItem(STORE.annotator, annotator.value.trim());
    if (annotator.value.trim()) clearMessage("unsigned");
  });
  const token = $("token");
  // `dad3d annotate serve` prints the URL with ?token= when it needs one.
  const fromUrl = new URLSearchParams(location.search).get("token");
  if (fromUrl) {
    localStorage.setItem(STORE.token, fromUrl);
    const q = new URLSearchParams(location.search);
    q.delete("token"); // out of the address bar (and of screenshots and history)
    const rest = q.toString();
    history.replaceState(null, "", `${location.pathname}${rest ? `?${rest}` : ""}${location.hash}`);
  }
  token.value = fromUrl || localStorage.getItem(STORE.token) || "";
  if (token.value) $("token-field").hidden = false;
  token.addEventListener("change", () => {
    localStorage.setItem(STORE.token, token.value.trim());
    start().catch(onError); // retry what the missing token stopped
  });
}

// ------------------------------------------------------------ start

/** Topology keys as docs/annotate.md names them ("faces", 191 keypoint vertices). */
function readTopology(topology) {
  state.faces = Uint32Array.from(topology.faces.flat());
  state.landmarks68 = topology.landmarks_68 || null; // {face: [...], bary: [[a, b, c], ...]}
  const kp = topology.keypoints_191 ?? topology.keypoints191 ?? topology.keypoints ?? [];
  state.keypoints = Array.isArray(kp) ? kp.flat() : Object.values(kp).flat();
  $("keypoints-toggle").hidden = !state.keypoints.length;
  imageView.setTopology(state.faces, uniqueEdges(state.faces), state.keypoints);
  state.vertexNames = topology.vertex_names || null; // {names: [...], index: [V]}
}

/** A pin's name: its vertex's (a 68-landmark, else its region), or that of the face's
 * vertex with the largest weight; "" when the server names none. */
function pinName(pin) {
  const vn = state.vertexNames;
  if (!vn) return "";
  let v = pin.vertex;
  if (v === undefined || v === null) {
    const k = pin.bary.indexOf(Math.max(...pin.bary));
    v = state.faces[3 * pin.face + k];
  }
  const i = vn.index[v];
  return i === undefined || i < 0 ? "" : vn.names[i];
}

async function start() {
  state.info = await api.info();
  showMessage(""); // past the token check: an earlier "needs a token" no longer holds
  if (state.info.token_required) $("token-field").hidden = false;
  $("track").textContent = state.info.track || track;
  if (state.info.user) {
    // a team member's own token: their name signs every edit
    $("annotator").value = state.info.user.name;
    $("annotator").readOnly = true;
    $("annotator").title = `signed in as ${state.info.user.name} (${state.info.user.role}) by your token`;
  }
  readTopology(await api.topology());
  state.images = await api.images();
  const fromHash = Number(new URLSearchParams(location.hash.slice(1)).get("image"));
  const first = state.images.find((im) => im.id === fromHash) || state.images[0];
  if (!first) {
    renderImageList($("image-list"), [], null, openImage);
    showMessage("This project has no images: add some with `dad3d annotate init PROJECT --images ...`.");
    return;
  }
  await openImage(first.id);
  document.body.dataset.ready = "1";
}

/** Hooks for tests and scripts (tests/annotate/test_browser.py). */
window.dad3d = {
  idle,
  imageToClient: (x, y) => imageView.clientOf(x, y),
  meshPointToClient3d: (point) => textured.clientOf(point),
  // A fixed turntable angle (radians, paused): for reproducible screenshots.
  setTurntable: (angle) => {
    turntable.setPlaying(false);
    turntable.angle = angle;
    turntable.render();
  },
  state: () => ({ imageId: state.imageId, version: state.current && state.current.version, pins: state.pins }),
  suggestions: () => suggestedPins(state.current),
};

bindControls();
start().catch(onError);
