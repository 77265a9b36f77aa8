// A small WebGL mesh renderer: one shader program (positions, normals, UVs and a
// per-vertex visibility), Lambert shading, optional image texture.
//
// GLSL ES 1.00 so that the same shaders run on WebGL2 and WebGL1.

const VERTEX_SHADER = `
attribute vec3 a_position;
attribute vec3 a_normal;
attribute vec2 a_uv;
attribute float a_visible;
uniform mat4 u_view;
uniform mat4 u_proj;
varying vec3 v_position;
varying vec3 v_normal;
varying vec2 v_uv;
varying float v_visible;
void main() {
  vec4 p = u_view * vec4(a_position, 1.0);
  v_position = p.xyz;
  // The view matrix is rigid, so it turns normals as it turns points.
  v_normal = (u_view * vec4(a_normal, 0.0)).xyz;
  v_uv = a_uv;
  v_visible = a_visible;
  gl_Position = u_proj * p;
}`;

const FRAGMENT_SHADER = `
precision mediump float;
uniform sampler2D u_texture;
uniform float u_textured;     // 1: the photo as texture, 0: u_color
uniform float u_holes;        // 1: discard what the camera does not see
uniform vec3 u_color;
varying vec3 v_position;
varying vec3 v_normal;
varying vec2 v_uv;
varying float v_visible;
void main() {
  if (u_holes > 0.5 && v_visible < 0.5) discard;
  vec3 n = normalize(v_normal);
  vec3 toEye = normalize(-v_position);
  // Two-sided: the model's winding is not assumed, the normal is turned to the eye.
  if (dot(n, toEye) < 0.0) n = -n;
  vec3 light = normalize(toEye + vec3(0.35, 0.45, 0.0));
  float lambert = max(dot(n, light), 0.0);
  vec3 color;
  if (u_textured > 0.5) {
    // The photo is already lit: shade it only a little, to show the shape.
    color = texture2D(u_texture, v_uv).rgb * (0.75 + 0.25 * lambert);
  } else {
    color = u_color * (0.18 + 0.82 * lambert);
  }
  gl_FragColor = vec4(color, 1.0);
}`;

function compile(gl, type, source) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) {
    throw new Error(`shader: ${gl.getShaderInfoLog(shader)}`);
  }
  return shader;
}

function link(gl) {
  const program = gl.createProgram();
  gl.attachShader(program, compile(gl, gl.VERTEX_SHADER, VERTEX_SHADER));
  gl.attachShader(program, compile(gl, gl.FRAGMENT_SHADER, FRAGMENT_SHADER));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) {
    throw new Error(`program: ${gl.getProgramInfoLog(program)}`);
  }
  return program;
}

export class MeshRenderer {
  /** @param {HTMLCanvasElement} canvas */
  constructor(canvas) {
    this.canvas = canvas;
    const opts = { antialias: false };
    this.gl = canvas.getContext("webgl2", opts) || canvas.getContext("webgl", opts);
    if (!this.gl) throw new Error("WebGL is not available in this browser");
    const gl = this.gl;
    this.webgl2 = typeof WebGL2RenderingContext !== "undefined" && gl instanceof WebGL2RenderingContext;
    // WebGL1 needs an extension for 32-bit indices (meshes over 65535 vertices).
    this.uint32 = this.webgl2 || !!gl.getExtension("OES_element_index_uint");
    this.program = link(gl);
    this.loc = {
      position: gl.getAttribLocation(this.program, "a_position"),
      normal: gl.getAttribLocation(this.program, "a_normal"),
      uv: gl.getAttribLocation(this.program, "a_uv"),
      visible: gl.getAttribLocation(this.program, "a_visible"),
      view: gl.getUniformLocation(this.program, "u_view"),
      proj: gl.getUniformLocation(this.program, "u_proj"),
      texture: gl.getUniformLocation(this.program, "u_texture"),
      textured: gl.getUniformLocation(this.program, "u_textured"),
      holes: gl.getUniformLocation(this.program, "u_holes"),
      color: gl.getUniformLocation(this.program, "u_color"),
    };
    this.buffers = {};
    this.count = 0;
    this.texture = null;
  }

  /** Whether WebGL runs in software (SwiftShader, llvmpipe...: no GPU), as the renderer's
   * name says where the browser tells it. */
  get software() {
    const gl = this.gl;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER) || "");
    return /swiftshader|llvmpipe|softpipe|software|microsoft basic render/i.test(name);
  }

  _buffer(name, target, data) {
    const gl = this.gl;
    if (!this.buffers[name]) this.buffers[name] = gl.createBuffer();
    gl.bindBuffer(target, this.buffers[name]);
    gl.bufferData(target, data, gl.DYNAMIC_DRAW);
  }

  /**
   * Upload a mesh. positions, normals: Float32Array (V*3); uvs: (V*2);
   * visible: (V); faces: (F*3) indices.
   */
  setMesh({ positions, normals, uvs, visible, faces }) {
    const gl = this.gl;
    const V = positions.length / 3;
    this._buffer("position", gl.ARRAY_BUFFER, positions);
    this._buffer("normal", gl.ARRAY_BUFFER, normals);
    this._buffer("uv", gl.ARRAY_BUFFER, uvs || new Float32Array(V * 2));
    this._buffer("visible", gl.ARRAY_BUFFER, visible || new Float32Array(V).fill(1));
    if (this.facesRef !== faces) {
      // The topology never changes for a project: upload the indices once.
      const big = V > 65535;
      if (big && !this.uint32) throw new Error("this WebGL cannot index more than 65535 vertices");
      this.indexType = big ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT;
      this._buffer("index", gl.ELEMENT_ARRAY_BUFFER, big ? Uint32Array.from(faces) : Uint16Array.from(faces));
      this.facesRef = faces;
      this.count = faces.length;
    }
  }

  /** The photo as texture; larger images are scaled to the GPU's limit first. */
  setTexture(image) {
    const gl = this.gl;
    const max = gl.getParameter(gl.MAX_TEXTURE_SIZE);
    let source = image;
    const w = image.width;
    const h = image.height;
    if (Math.max(w, h) > max) {
      const s = max / Math.max(w, h);
      source = document.createElement("canvas");
      source.width = Math.floor(w * s);
      source.height = Math.floor(h * s);
      source.getContext("2d").drawImage(image, 0, 0, source.width, source.height);
    }
    if (!this.texture) this.texture = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    // No flip: texture row 0 is the image's top row, so v = y / height.
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, source);
    // Clamped, linear and without mipmaps: valid for any size on WebGL1 too.
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
  }

  /** Match the drawing buffer to the canvas's CSS size (times the pixel ratio). */
  resize() {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(this.canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(this.canvas.clientHeight * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
    return w / h;
  }

  _attribute(name, size) {
    const gl = this.gl;
    const loc = this.loc[name];
    if (loc < 0) return; // optimised away
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buffers[name]);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
  }

  /**
   * Draw the mesh.
   * @param {object} o
   * @param {Float32Array} o.view, o.proj  4x4 matrices
   * @param {boolean} o.textured  use the photo (else o.color)
   * @param {boolean} o.holes     discard vertices the camera does not see
   */
  draw({ view, proj, textured = false, holes = false, color = [0.78, 0.74, 0.7], background = [0.12, 0.13, 0.15] }) {
    const gl = this.gl;
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.clearColor(background[0], background[1], background[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!this.count) return;
    gl.enable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE); // holes show the inside: draw both sides
    gl.useProgram(this.program);
    this._attribute("position", 3);
    this._attribute("normal", 3);
    this._attribute("uv", 2);
    this._attribute("visible", 1);
    gl.uniformMatrix4fv(this.loc.view, false, view);
    gl.uniformMatrix4fv(this.loc.proj, false, proj);
    gl.uniform1f(this.loc.textured, textured && this.texture ? 1 : 0);
    gl.uniform1f(this.loc.holes, holes ? 1 : 0);
    gl.uniform3fv(this.loc.color, color);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.uniform1i(this.loc.texture, 0);
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buffers.index);
    gl.drawElements(gl.TRIANGLES, this.count, this.indexType, 0);
  }
}
