// nevstereo's report viewer: WebGL2, no library. Reads the JSON in <script id="nv-data">, draws the mesh (vertex
// colours, shaded by face normals), the points and the camera frusta (input and refined poses); orbit (drag),
// pan (right or shift drag), zoom (wheel); a toggle per layer; clicking a frustum (or a thumbnail) shows that
// view's image, depth and confidence. With #selftest in the URL it writes its checks into <pre id="selftest">.
// For a page around it (nevstereo view's live panel): nevstereoViewer.camera() is the camera (eye, target, up,
// vertical field of view in radians, aspect), and nevstereoViewer.onChange, when set, is called after each draw.
(function () {
  'use strict';
  const errors = [];
  window.addEventListener('error', (e) => {
    const t = e.target;
    errors.push(t && t !== window && t.src ? 'failed to load ' + t.src : String(e.message || e));
  }, true);
  window.addEventListener('unhandledrejection', (e) => errors.push('unhandled rejection: ' + e.reason));
  const consoleError = console.error.bind(console);
  console.error = function (...a) { errors.push(a.map(String).join(' ')); consoleError(...a); };

  const V = { frustaCount: 0, refinedFrustaCount: 0, errors: errors, ready: false };
  window.nevstereoViewer = V;
  const canvas = document.getElementById('nv-canvas');
  let gl = null, draw = null, D = {};
  try { main(); } catch (e) { errors.push('viewer: ' + (e && e.stack || e)); }

  function main() {
    const dataEl = document.getElementById('nv-data');
    if (!dataEl || !canvas) return;
    D = JSON.parse(dataEl.textContent);

    function bytes(s) {
      const bin = atob(s), u = new Uint8Array(bin.length);
      for (let i = 0; i < bin.length; i++) u[i] = bin.charCodeAt(i);
      return u.buffer;
    }
    const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
    const scl = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return scl(a, 1 / l); };
    function mul(a, b) { // column-major 4x4
      const o = new Float32Array(16);
      for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) {
        let s = 0; for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k]; o[c * 4 + r] = s;
      }
      return o;
    }
    function perspective(fovy, aspect, n, f) {
      const t = 1 / Math.tan(fovy / 2), o = new Float32Array(16);
      o[0] = t / aspect; o[5] = t; o[10] = (f + n) / (n - f); o[11] = -1; o[14] = 2 * f * n / (n - f);
      return o;
    }
    function lookAt(eye, at, up) {
      const z = norm(sub(eye, at)), x = norm(cross(up, z)), y = cross(z, x);
      return new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
        -dot(x, eye), -dot(y, eye), -dot(z, eye), 1]);
    }

    gl = canvas.getContext('webgl2', { antialias: true, preserveDrawingBuffer: true });
    if (!gl) { errors.push('WebGL2 is not available'); canvas.insertAdjacentHTML('afterend', '<p>WebGL2 is not available in this browser.</p>'); return; }
    function shader(type, src) {
      const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    }
    const prog = gl.createProgram();
    gl.attachShader(prog, shader(gl.VERTEX_SHADER, `#version 300 es
      in vec3 p; in vec4 c; uniform mat4 m; uniform float ps; out vec4 vc; out vec3 wp;
      void main() { gl_Position = m * vec4(p, 1.0); gl_PointSize = ps; vc = c; wp = p; }`));
    gl.attachShader(prog, shader(gl.FRAGMENT_SHADER, `#version 300 es
      precision highp float; in vec4 vc; in vec3 wp; uniform int mode; uniform vec3 L; uniform vec4 uc; out vec4 o;
      void main() {
        if (mode == 0) { vec3 n = normalize(cross(dFdx(wp), dFdy(wp))); o = vec4(vc.rgb * (0.35 + 0.65 * abs(dot(n, L))), 1.0); }
        else if (mode == 1) { o = vec4(vc.rgb, 1.0); } else { o = uc; }
      }`));
    gl.bindAttribLocation(prog, 0, 'p'); gl.bindAttribLocation(prog, 1, 'c');
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
    const U = {};
    for (const n of ['m', 'ps', 'mode', 'L', 'uc']) U[n] = gl.getUniformLocation(prog, n);

    function vao(pos, col, idx) {
      const a = gl.createVertexArray(); gl.bindVertexArray(a);
      const b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.bufferData(gl.ARRAY_BUFFER, pos, gl.STATIC_DRAW);
      gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 3, gl.FLOAT, false, 0, 0);
      if (col) {
        const cb = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, cb); gl.bufferData(gl.ARRAY_BUFFER, col, gl.STATIC_DRAW);
        gl.enableVertexAttribArray(1); gl.vertexAttribPointer(1, 4, gl.UNSIGNED_BYTE, true, 0, 0);
      }
      if (idx) { const ib = gl.createBuffer(); gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib); gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, idx, gl.STATIC_DRAW); }
      gl.bindVertexArray(null);
      return a;
    }
    const layers = {};
    if (D.mesh) {
      const idx = new Uint32Array(bytes(D.mesh.indices));
      layers.mesh = { vao: vao(new Float32Array(bytes(D.mesh.positions)), new Uint8Array(bytes(D.mesh.colours)), idx), n: idx.length };
    }
    if (D.points) {
      const pos = new Float32Array(bytes(D.points.positions));
      layers.points = { vao: vao(pos, new Uint8Array(bytes(D.points.colours))), n: pos.length / 3 };
    }
    const EDGES = [0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1];
    function frustumLayer(list) {
      const v = [];
      for (const f of list) {
        // the eight edges: apex to corners, then the image rectangle
        for (const k of EDGES) v.push(f.pts[3 * k], f.pts[3 * k + 1], f.pts[3 * k + 2]);
      }
      return { vao: vao(new Float32Array(v)), list: list };
    }
    for (const k of ['input', 'refined']) if (D.frusta && D.frusta[k]) layers[k] = frustumLayer(D.frusta[k]);
    const COLOURS = { input: [0.85, 0.35, 0.1, 1], refined: [0.1, 0.45, 0.9, 1], selected: [1, 0.85, 0, 1] };

    const centre = D.centre, radius = D.radius, up = norm(D.up);
    let e1 = norm(cross(up, Math.abs(up[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0])), e2 = cross(up, e1);
    const cam = { target: centre.slice(), dist: radius * 2.6, yaw: 0, pitch: 0.5 };
    // start from behind the first camera, looking at what the cameras look at
    const firstList = (layers.input || layers.refined || { list: [] }).list;
    if (firstList.length) {
      const f = firstList[0].pts, d = sub([f[0], f[1], f[2]], centre);
      const h = [dot(d, e1), dot(d, e2)], hz = dot(d, up), cd = Math.hypot(d[0], d[1], d[2]);
      if (Math.hypot(h[0], h[1]) > 1e-9) cam.yaw = Math.atan2(h[1], h[0]);
      cam.pitch = Math.max(-1.4, Math.min(1.4, Math.atan2(hz, Math.hypot(h[0], h[1])) + 0.25));
      if (cd > 0) cam.dist = cd * 2.2;
    }
    let selected = -1, mvp = null;
    const FOVY = 0.8;
    V.camera = () => ({ eye: eye(), target: cam.target.slice(), up: up.slice(), fovy: FOVY,
      aspect: Math.max(1, canvas.clientWidth) / Math.max(1, canvas.clientHeight) });
    function eye() {
      const dir = add(scl(add(scl(e1, Math.cos(cam.yaw)), scl(e2, Math.sin(cam.yaw))), Math.cos(cam.pitch)), scl(up, Math.sin(cam.pitch)));
      return add(cam.target, scl(dir, cam.dist));
    }
    function on(name) { const el = document.getElementById('nv-layer-' + name); return !el || el.checked; }

    draw = function () {
      const dpr = window.devicePixelRatio || 1;
      const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
      if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
      gl.viewport(0, 0, w, h);
      gl.clearColor(0.96, 0.96, 0.97, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.enable(gl.DEPTH_TEST);
      gl.useProgram(prog);
      const E = eye();
      mvp = mul(perspective(FOVY, w / h, cam.dist * 0.01, cam.dist * 10 + radius * 4), lookAt(E, cam.target, up));
      gl.uniformMatrix4fv(U.m, false, mvp);
      gl.uniform3fv(U.L, norm(sub(E, cam.target)));
      if (layers.mesh && on('mesh')) {
        gl.uniform1i(U.mode, 0); gl.bindVertexArray(layers.mesh.vao);
        gl.drawElements(gl.TRIANGLES, layers.mesh.n, gl.UNSIGNED_INT, 0);
      }
      if (layers.points && on('points')) {
        gl.uniform1i(U.mode, 1); gl.uniform1f(U.ps, 2.0 * dpr); gl.bindVertexArray(layers.points.vao);
        gl.drawArrays(gl.POINTS, 0, layers.points.n);
      }
      V.frustaCount = 0; V.refinedFrustaCount = 0;
      gl.uniform1i(U.mode, 2);
      for (const k of ['input', 'refined']) {
        const L = layers[k];
        if (!L || !on(k)) continue;
        gl.bindVertexArray(L.vao);
        for (let i = 0; i < L.list.length; i++) {
          gl.uniform4fv(U.uc, i === selected ? COLOURS.selected : COLOURS[k]);
          gl.drawArrays(gl.LINES, i * 16, 16);
          if (k === 'input') V.frustaCount++; else V.refinedFrustaCount++;
        }
      }
      gl.bindVertexArray(null);
      if (V.onChange) V.onChange();
    };
    let pending = false;
    function redraw() { if (!pending) { pending = true; requestAnimationFrame(() => { pending = false; draw(); }); } }

    function project(p) {
      const x = mvp[0] * p[0] + mvp[4] * p[1] + mvp[8] * p[2] + mvp[12];
      const y = mvp[1] * p[0] + mvp[5] * p[1] + mvp[9] * p[2] + mvp[13];
      const w = mvp[3] * p[0] + mvp[7] * p[1] + mvp[11] * p[2] + mvp[15];
      if (w <= 0) return null;
      return [(x / w + 1) / 2 * canvas.clientWidth, (1 - y / w) / 2 * canvas.clientHeight];
    }
    function segDist(q, a, b) {
      const ab = [b[0] - a[0], b[1] - a[1]], t = Math.max(0, Math.min(1, ((q[0] - a[0]) * ab[0] + (q[1] - a[1]) * ab[1]) / ((ab[0] * ab[0] + ab[1] * ab[1]) || 1)));
      return Math.hypot(q[0] - a[0] - t * ab[0], q[1] - a[1] - t * ab[1]);
    }
    function pick(x, y) {
      let best = -1, bd = 14;
      for (const k of ['refined', 'input']) {
        const L = layers[k];
        if (!L || !on(k)) continue;
        L.list.forEach((f, i) => {
          const P = [0, 1, 2, 3, 4].map((j) => project([f.pts[3 * j], f.pts[3 * j + 1], f.pts[3 * j + 2]]));
          if (P.some((p) => !p)) return;
          for (let e = 0; e < 16; e += 2) { const d = segDist([x, y], P[EDGES[e]], P[EDGES[e + 1]]); if (d < bd) { bd = d; best = i; } }
        });
      }
      return best;
    }
    function select(i) {
      selected = i;
      const panel = document.getElementById('nv-panel');
      const v = (D.views || [])[i];
      if (panel && v) {
        const img = (src, label) => src ? `<figure><img src="${src}" alt="${label}"><figcaption>${label}</figcaption></figure>` : '';
        panel.innerHTML = `<h4>${v.name.replace(/[<&]/g, '')}</h4>` + img(v.image, 'image') + img(v.depth, 'depth') + img(v.confidence, 'confidence');
      }
      document.querySelectorAll('.nv-thumb').forEach((t) => t.classList.toggle('sel', Number(t.dataset.view) === i));
      redraw();
    }
    V.select = select;

    let drag = null;
    canvas.addEventListener('contextmenu', (e) => e.preventDefault());
    canvas.addEventListener('mousedown', (e) => { drag = { x: e.clientX, y: e.clientY, moved: 0, pan: e.button === 2 || e.shiftKey }; });
    window.addEventListener('mouseup', (e) => {
      if (drag && drag.moved < 4 && e.target === canvas) {
        const r = canvas.getBoundingClientRect(), i = pick(e.clientX - r.left, e.clientY - r.top);
        if (i >= 0) select(i);
      }
      drag = null;
    });
    window.addEventListener('mousemove', (e) => {
      if (!drag) return;
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY; drag.moved += Math.abs(dx) + Math.abs(dy);
      if (drag.pan) {
        const E = eye(), z = norm(sub(E, cam.target)), x = norm(cross(up, z)), y = cross(z, x), k = cam.dist / canvas.clientHeight;
        cam.target = add(cam.target, add(scl(x, -dx * k), scl(y, dy * k)));
      } else {
        cam.yaw -= dx * 0.008; cam.pitch = Math.max(-1.5, Math.min(1.5, cam.pitch + dy * 0.008));
      }
      redraw();
    });
    canvas.addEventListener('wheel', (e) => { e.preventDefault(); cam.dist *= Math.exp(e.deltaY * 0.001); redraw(); }, { passive: false });
    document.querySelectorAll('.nv-layer').forEach((el) => el.addEventListener('change', redraw));
    document.querySelectorAll('.nv-thumb').forEach((t) => t.addEventListener('click', () => select(Number(t.dataset.view))));
    window.addEventListener('resize', redraw);

    draw();
    if ((D.views || []).length) select(0);
    draw();
    V.ready = true;
  }

  function selftest() {
    let variance = 0, w = 0, h = 0;
    if (gl && draw) {
      draw();
      w = canvas.width; h = canvas.height;
      const px = new Uint8Array(w * h * 4);
      gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
      let s = 0, s2 = 0, n = 0;
      for (let i = 0; i < px.length; i += 4 * 7) { const l = 0.299 * px[i] + 0.587 * px[i + 1] + 0.114 * px[i + 2]; s += l; s2 += l * l; n++; }
      variance = n ? s2 / n - (s / n) * (s / n) : 0;
    }
    const out = {
      errors: errors,
      canvas: { width: w, height: h, variance: variance },
      frustaCount: V.frustaCount,
      refinedFrustaCount: V.refinedFrustaCount,
      views: (D.views || []).length,
      images: Array.from(document.images).map((i) => ({ src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0 })),
      videos: Array.from(document.querySelectorAll('video')).map((v) => ({ src: v.currentSrc || v.getAttribute('src'), ok: !v.error && v.readyState >= 1 })),
    };
    let pre = document.getElementById('selftest');
    if (!pre) { pre = document.createElement('pre'); pre.id = 'selftest'; document.body.appendChild(pre); }
    pre.textContent = JSON.stringify(out);
  }
  if (location.hash.indexOf('selftest') >= 0) {
    if (document.readyState === 'complete') selftest(); else window.addEventListener('load', selftest);
  }
})();
