// nevstereo view's live panel: renders of the field at the 3D view's camera (window.nevstereoViewer.camera()),
// a quarter size while the camera moves, the full size 300 ms after it stops; one request in flight, and only
// the newest waiting one is kept.
(function () {
  'use strict';
  const V = window.nevstereoViewer, img = document.getElementById('nv-live');
  const status = document.getElementById('nv-live-status');
  const output = document.getElementById('nv-live-output'), width = document.getElementById('nv-live-width');
  if (!V || !V.camera) { status.textContent = 'the 3D view did not start: ' + ((V && V.errors) || []).join('; '); return; }
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
  // the request for the 3D view's camera at `scale` of the chosen width (OpenCV axes: x right, y down, z forward)
  function request(scale) {
    const c = V.camera();
    const W = Math.max(8, Math.round(Number(width.value) * scale)), H = Math.max(6, Math.round(W / c.aspect));
    const f = 0.5 * H / Math.tan(c.fovy / 2);
    const z = norm(sub(c.target, c.eye)), x = norm(cross(z, c.up)), y = cross(z, x), e = c.eye;
    const c2w = [x[0], y[0], z[0], e[0], x[1], y[1], z[1], e[1], x[2], y[2], z[2], e[2], 0, 0, 0, 1];
    return { c2w: c2w, fx: f, fy: f, cx: W / 2, cy: H / 2, width: W, height: H, output: output.value };
  }
  let busy = false, waiting = null, timer = null, url = null;
  async function send(body, full) {
    busy = true;
    const t0 = performance.now();
    try {
      const r = await window.fetch('render', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
      if (!r.ok) {
        status.textContent = 'render failed: HTTP ' + r.status + ': ' + (await r.text());
      } else {
        const blob = await r.blob();
        if (url) URL.revokeObjectURL(url);
        url = URL.createObjectURL(blob);
        img.src = url;
        const s = ((performance.now() - t0) / 1000).toFixed(2);
        status.textContent = body.width + 'x' + body.height + ' ' + body.output + (full ? '' : ' (moving: quarter size)') + ' in ' + s + ' s (server ' + r.headers.get('X-Render-Seconds') + ' s)';
      }
    } catch (e) {
      status.textContent = 'render failed: ' + e;
    }
    busy = false;
    if (waiting) { const w = waiting; waiting = null; send(w.body, w.full); }
  }
  function want(full) {
    const body = request(full ? 1 : 0.25);
    if (busy) waiting = { body: body, full: full }; else send(body, full);
  }
  let last = '';
  V.onChange = function () {
    const key = JSON.stringify(V.camera());
    if (key === last) return;
    last = key;
    want(false);
    clearTimeout(timer);
    timer = setTimeout(() => want(true), 300);
  };
  output.addEventListener('change', () => want(true));
  width.addEventListener('change', () => want(true));
  last = JSON.stringify(V.camera());
  want(true);
})();
