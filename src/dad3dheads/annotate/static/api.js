// The annotation server's JSON API (docs/annotate.md), as small async functions.
//
// Every request carries X-Annotator (recorded with each edit) and, once the user
// has typed one, X-Dad3d-Token (required when the server is not bound to
// localhost). Routes that read or write an annotation take ?track=.

/** An HTTP error with the server's status code and its FastAPI `detail`. */
export class ApiError extends Error {
  constructor(status, detail) {
    super(typeof detail === "string" ? detail : JSON.stringify(detail));
    this.name = "ApiError";
    this.status = status;
    this.detail = detail;
  }
}

/**
 * @param {object} opts
 * @param {() => string} opts.annotator  the name sent as X-Annotator
 * @param {() => string} opts.token      the token sent as X-Dad3d-Token ("" for none)
 * @param {string} [opts.track]          the annotation track (default "main")
 * @param {() => void} [opts.onReachable] called whenever the server answered (any status)
 */
export function createApi({ annotator, token, track = "main", onReachable = () => {} }) {
  // Relative URLs so that the tool also works behind a path prefix.
  const trackQuery = `?track=${encodeURIComponent(track)}`;

  function headers(json) {
    const h = { "X-Annotator": annotator() || "anonymous" };
    const t = token();
    if (t) h["X-Dad3d-Token"] = t;
    if (json) h["Content-Type"] = "application/json";
    return h;
  }

  async function request(method, path, body) {
    let res;
    try {
      res = await fetch(`api/${path}`, {
        method,
        headers: headers(body !== undefined),
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (err) {
      // no answer at all (server down, network gone): status 0, said as such
      throw new ApiError(0, `the server cannot be reached (${err.message})`);
    }
    onReachable(); // an answer came: a "cannot be reached" on screen no longer holds
    if (!res.ok) {
      let detail = res.statusText;
      try {
        const j = await res.json();
        detail = j.detail ?? j;
      } catch {
        /* not JSON: keep the status text */
      }
      throw new ApiError(res.status, detail);
    }
    const type = res.headers.get("content-type") || "";
    return type.includes("json") ? res.json() : res.blob();
  }

  const image = (id, route = "") => `images/${id}${route}${trackQuery}`;

  return {
    info: () => request("GET", "info"),
    topology: () => request("GET", "topology"),
    images: () => request("GET", `images${trackQuery}`),
    annotation: (id) => request("GET", image(id)),
    // Through fetch, not <img src>, so that the token header goes along.
    imageFile: (id) => request("GET", `images/${id}/file`),
    thumb: (id) => request("GET", `images/${id}/thumb`),
    // The fitted mesh as little-endian float32 bytes (docs/annotate.md): 114 KB against
    // 255 KB of JSON for the open head model, parsed without a JSON pass.
    mesh: async (id) => decodeMesh(await request("GET", `${image(id, "/mesh")}&format=binary`)),
    putPins: (id, pins, baseVersion) =>
      request("PUT", image(id, "/pins"), { pins, base_version: baseVersion }),
    putPoints: (id, points, baseVersion) =>
      request("PUT", image(id, "/points"), { points, base_version: baseVersion }),
    putStatus: (id, status, baseVersion) =>
      request("PUT", image(id, "/status"), { status, base_version: baseVersion }),
    putAttributes: (id, attributes, baseVersion) =>
      request("PUT", image(id, "/attributes"), { attributes, base_version: baseVersion }),
    putReview: (id, verdict, comment, baseVersion) =>
      request("PUT", image(id, "/review"), { verdict, comment, base_version: baseVersion }),
    quality: (id) => request("GET", `images/${id}/quality`),
    suggest: (id, box) => request("POST", image(id, "/suggest"), box ? { box } : {}),
    annotationIn: (id, otherTrack) => request("GET", `images/${id}?track=${encodeURIComponent(otherTrack)}`),
    undo: (id, baseVersion) => request("POST", image(id, "/undo"), { base_version: baseVersion }),
    redo: (id, baseVersion) => request("POST", image(id, "/redo"), { base_version: baseVersion }),
  };
}

/** The binary mesh (float32 vertices_px V x 3, float32 vertices_camera V x 3, V bytes of
 * visible) as the JSON form's arrays of rows. */
async function decodeMesh(blob) {
  const buf = await blob.arrayBuffer();
  const V = buf.byteLength / 25;
  if (!Number.isInteger(V)) throw new Error(`a mesh of ${buf.byteLength} bytes is not 25 per vertex`);
  const px = new Float32Array(buf, 0, 3 * V);
  const cam = new Float32Array(buf, 12 * V, 3 * V);
  const vis = new Uint8Array(buf, 24 * V, V);
  const rows = (a) => Array.from({ length: V }, (_, v) => [a[3 * v], a[3 * v + 1], a[3 * v + 2]]);
  return { vertices_px: rows(px), vertices_camera: rows(cam), visible: Array.from(vis, Boolean) };
}
