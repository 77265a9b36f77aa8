// The DOM panels around the canvases: image list, pin list, attributes form and
// the status-bar message. Each function renders from data and reports user
// actions through callbacks; none of them talks to the server.

/** The dataset's attribute fields (dad3dheads.data.format.ATTRIBUTES). */
export const ATTRIBUTES = [
  ["quality", ["hq", "lq"]],
  ["gender", ["female", "male", "undefined"]],
  ["expression", [true, false]],
  ["age", ["child", "young", "middle_aged", "senior"]],
  ["occlusions", [true, false]],
  ["pose", ["front", "sided", "atypical"]],
  ["standard light", [true, false]], // the key has a space, as in the dataset
];

function el(tag, props = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k === "dataset") Object.assign(node.dataset, v);
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k in node && typeof v !== "string") node[k] = v;
    else node.setAttribute(k, v);
  }
  node.append(...children);
  return node;
}

const statusLabel = (s) => (s || "todo").replace("_", " ");

/** The sidebar: one button per image, its status, the current one marked. */
/** Thumbnails, loaded when their item scrolls into view (through the API, so that the
 * token goes along), kept as object URLs for the page's life. */
const thumbs = new Map();
let thumbObserver = null;

function observeThumb(img, id, loadThumb) {
  if (thumbs.has(id)) {
    img.src = thumbs.get(id);
    return;
  }
  if (!thumbObserver) {
    thumbObserver = new IntersectionObserver((entries) => {
      for (const e of entries) {
        if (!e.isIntersecting) continue;
        thumbObserver.unobserve(e.target);
        const tid = Number(e.target.dataset.thumb);
        e.target._load(tid)
          .then((blob) => {
            const url = URL.createObjectURL(blob);
            thumbs.set(tid, url);
            e.target.src = url;
          })
          .catch(() => e.target.remove()); // no thumbnail: the name is enough
      }
    });
  }
  img.dataset.thumb = String(id);
  img._load = loadThumb;
  thumbObserver.observe(img);
}

export function renderImageList(ul, images, currentId, onOpen, loadThumb = null) {
  ul.replaceChildren(
    ...images.map((im) =>
      el(
        "li",
        {},
        el(
          "button",
          {
            type: "button",
            "aria-current": String(im.id === currentId),
            "aria-label": `image ${im.id}: ${im.file}, ${statusLabel(im.status)}`,
            "data-testid": "image-item",
            dataset: { id: String(im.id) },
            onclick: () => onOpen(im.id),
          },
          ...(loadThumb ? [thumbImg(im.id, loadThumb)] : []),
          el("span", { class: "file" }, im.original_name || im.file || `image ${im.id}`),
          el("span", { class: `badge ${im.status || "todo"}` }, statusLabel(im.status)),
        ),
      ),
    ),
  );
}

function thumbImg(id, loadThumb) {
  const img = el("img", { class: "thumb", alt: "", "data-testid": "thumb", width: "48", height: "48" });
  observeThumb(img, id, loadThumb);
  return img;
}

export function renderStatus(span, status) {
  span.textContent = statusLabel(status);
  span.className = `badge ${status || "todo"}`;
}

/** What a pin is pinned by: a vertex, or a face and weights. */
function pinWhat(pin) {
  if (pin.vertex !== undefined && pin.vertex !== null) return `v${pin.vertex}`;
  return `f${pin.face}`;
}

/**
 * The pin list: target pixel and residual per pin; click selects, the button removes.
 * @param {{select: (i: number) => void, remove: (i: number) => void}} on
 */
export function renderPinList(ol, pins, residuals, selected, on, nameOf = () => "") {
  ol.replaceChildren(
    ...pins.map((pin, i) => {
      const r = residuals ? residuals[i] : undefined;
      return el(
        "li",
        {
          "data-testid": "pin-item",
          "aria-selected": String(i === selected),
          dataset: { index: String(i), x: pin.x.toFixed(2), y: pin.y.toFixed(2) },
          onclick: () => on.select(i),
        },
        el("span", { class: "index" }, `${i + 1}.`),
        el(
          "span",
          { class: "pin-name", "data-testid": "pin-name", title: pinWhat(pin) },
          `${nameOf(pin) || pinWhat(pin)} → ${pin.x.toFixed(1)}, ${pin.y.toFixed(1)}`,
        ),
        el("span", { class: "residual", "data-testid": "pin-residual" }, Number.isFinite(r) ? `${r.toFixed(2)} px` : ""),
        el(
          "button",
          {
            type: "button",
            "aria-label": `remove pin ${i + 1}`,
            onclick: (e) => {
              e.stopPropagation();
              on.remove(i);
            },
          },
          "×",
        ),
      );
    }),
  );
}

/** A select per attribute ("—" = not set); `onChange(attributes)` with all set fields. */
export function buildAttributesForm(form, onChange) {
  const encode = (v) => (typeof v === "boolean" ? (v ? "yes" : "no") : v);
  for (const [key, values] of ATTRIBUTES) {
    const id = `attr-${key.replace(" ", "-")}`;
    const select = el(
      "select",
      { id, "aria-label": key, "data-testid": id, dataset: { key } },
      el("option", { value: "" }, "—"),
      ...values.map((v) => el("option", { value: encode(v) }, encode(v))),
    );
    select.addEventListener("change", () => onChange(readAttributes(form)));
    form.append(el("label", { for: id }, key), select);
  }
}

export function readAttributes(form) {
  const out = {};
  for (const select of form.querySelectorAll("select")) {
    const v = select.value;
    if (v === "") continue;
    out[select.dataset.key] = v === "yes" ? true : v === "no" ? false : v;
  }
  return out;
}

export function writeAttributes(form, attributes) {
  for (const select of form.querySelectorAll("select")) {
    const v = (attributes || {})[select.dataset.key];
    // The dataset reader also accepts "true" / "false" strings for booleans.
    select.value = v === true || v === "true" ? "yes" : v === false || v === "false" ? "no" : v ?? "";
  }
}

let messageTimer = null;

/** A status-bar message; errors stay until the next one, others fade after a while
 * (`detail`: the server's own words, shown on hover). */
export function showMessage(text, { error = false, detail = "", kind = "" } = {}) {
  const span = document.getElementById("message");
  span.textContent = text;
  span.dataset.kind = kind;
  span.title = detail; // the server's own words, on hover
  span.classList.toggle("error", error);
  span.setAttribute("role", error ? "alert" : "status");
  clearTimeout(messageTimer);
  if (!error && text) messageTimer = setTimeout(() => (span.textContent = ""), 6000);
}

/** Clear the status bar's message if it is one of ``kind`` (e.g. "unreachable" once the
 * server answers again); any other message stays. */
export function clearMessage(kind) {
  const span = document.getElementById("message");
  if (span.dataset.kind === kind) showMessage("");
}
