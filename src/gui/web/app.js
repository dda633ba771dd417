// cuetrack's GUI: polls /api/state, loads each camera's latest frame (and, with the mask
// layer on, its foreground mask) when the frame set changes, and draws the camera views,
// the floor and the 3D scene. Controls POST to /api/<action> with the control token in the
// X-Cuetrack-Token header.
'use strict';

const $ = (id) => document.getElementById(id);
const POLL_MS = 150;
let scene = null;
let state = null;
const cams = []; // per camera: {canvas, ctx, caption, drawn, loading, labels}
let tableIds = '';

const colour = (id) => `hsl(${(id * 67) % 360}, 85%, 45%)`;

// The token may come in the address (http://host:port/#token=...); it is taken out of it
// at once, so that it stays in neither the address bar nor the browser's history.
(function tokenFromHash() {
  const m = /token=([^&]+)/.exec(location.hash);
  if (m) {
    $('token').value = decodeURIComponent(m[1]);
    history.replaceState(null, '', location.pathname + location.search);
  }
})();

// The control row's message: what a control did (`ok`), or why it was refused.
function say(text, ok) {
  const m = $('message');
  m.textContent = text;
  m.className = ok ? 'ok' : 'error';
}

// POSTs a control; on success says `done` (a string, or a function of the reply).
async function control(action, body, done) {
  say('', true);
  try {
    const r = await fetch('/api/' + action, {
      method: 'POST',
      headers: { 'Content-Type': 'application/json', 'X-Cuetrack-Token': $('token').value },
      body: JSON.stringify(body || {}),
    });
    const reply = await r.json();
    if (!r.ok) {
      say(reply.error || r.statusText, false);
    } else if (done) {
      say(typeof done === 'function' ? done(reply) : done, true);
    }
    return r.ok;
  } catch (e) {
    say(String(e), false);
    return false;
  }
}

$('start').onclick = () => control('start', {}, 'started: tracking the cameras');
$('stop').onclick = () => control('stop', {}, 'stopped: no frame sets are tracked, and the robot is stopped');
// A reset is refused while a hazard is present, so a taken one has released the stop.
$('reset').onclick = () => control('reset', {}, 'reset: the stop is released, the robot may move');
$('train').onclick = () => {
  const frames = Number($('train-frames').value);
  control('train', { frames }, `training a new background from the next ${frames} frame sets`);
};
$('revert').onclick = () => control('revert-background', {}, 'reverting to the background the last training replaced');
$('mode-all').onchange = () => control('select', { ids: 'all' });
$('mode-these').onchange = () => {
  if (state) control('select', { ids: state.view.targets.map((t) => t.id) });
};
$('help-toggle').onclick = () => {
  const help = $('help');
  help.hidden = !help.hidden;
  $('help-toggle').setAttribute('aria-expanded', String(!help.hidden));
};

const layer = (name) => $('layer-' + name).checked;
for (const name of ['mask', 'occupancy', 'trails', 'truth']) {
  $('layer-' + name).onchange = () => {
    document.body.dataset['layer' + name[0].toUpperCase() + name.slice(1)] = layer(name) ? '1' : '0';
    if (name === 'mask') cams.forEach((c) => { c.drawn = -1; });
    if (state) { drawFloor(state.view, state.safety); draw3d(state.view); }
  };
  document.body.dataset['layer' + name[0].toUpperCase() + name.slice(1)] = layer(name) ? '1' : '0';
}

// ---- a camera view, large ------------------------------------------------------------

let zoomed = null; // the camera index shown large, or null
function openZoom(i) {
  zoomed = i;
  const big = $('zoom-canvas');
  big.width = cams[i].canvas.width;
  big.height = cams[i].canvas.height;
  $('zoom').hidden = false;
  copyZoom();
}
function closeZoom() {
  zoomed = null;
  $('zoom').hidden = true;
}
function copyZoom() {
  if (zoomed === null) return;
  $('zoom-canvas').getContext('2d').drawImage(cams[zoomed].canvas, 0, 0);
  $('zoom-caption').textContent = cams[zoomed].caption.textContent + ' (click or Escape to close)';
}
$('zoom').onclick = closeZoom;
window.addEventListener('keydown', (e) => { if (e.key === 'Escape') closeZoom(); });

function buildCameras() {
  const box = $('cameras');
  scene.cameras.forEach((c, i) => {
    const fig = document.createElement('figure');
    const canvas = document.createElement('canvas');
    canvas.className = 'camera';
    canvas.width = c.width_px;
    canvas.height = c.height_px;
    canvas.dataset.camera = String(i);
    canvas.title = 'click to open large';
    canvas.onclick = () => openZoom(i);
    const caption = document.createElement('figcaption');
    fig.append(canvas, caption);
    box.append(fig);
    cams.push({ canvas, ctx: canvas.getContext('2d'), caption, drawn: -1, loading: false });
  });
}

// Labels go above their box, or below the labels already placed where they would overlap
// (people side by side, or one behind another, have boxes that start at the same height).
function placeLabels(ctx, items, height) {
  const placed = [];
  const overlaps = (a, b) => a.x < b.x + b.w && b.x < a.x + a.w && a.y < b.y + b.h && b.y < a.y + a.h;
  for (const it of items) {
    const r = { x: it.x, y: Math.max(0, it.y - 22), w: ctx.measureText(it.label).width + 8, h: 22 };
    for (let tries = 0; tries < 20 && placed.some((p) => overlaps(p, r)); tries++) {
      r.y += 23;
    }
    r.y = Math.min(r.y, height - 22);
    placed.push(r);
    it.rect = r;
  }
  return placed;
}

function drawCamera(i, img, view, mask) {
  const cam = cams[i];
  const ctx = cam.ctx;
  const { width, height } = cam.canvas;
  if (img) {
    ctx.drawImage(img, 0, 0, width, height);
  } else {
    ctx.fillStyle = '#333';
    ctx.fillRect(0, 0, width, height);
    ctx.fillStyle = '#ff8a80';
    ctx.font = 'bold 28px sans-serif';
    ctx.fillText('camera lost', 20, 50);
  }
  if (mask) ctx.drawImage(mask, 0, 0, width, height);
  ctx.lineWidth = 3;
  ctx.font = 'bold 18px sans-serif';
  const labels = [];
  for (const t of view.targets) {
    const b = t.boxes_px[i];
    if (!b) continue;
    const visible = t.visible[i];
    ctx.strokeStyle = visible ? colour(t.id) : 'rgba(220,220,220,0.9)';
    ctx.setLineDash(visible ? [] : [8, 6]);
    ctx.strokeRect(b[0], b[1], b[2] - b[0], b[3] - b[1]);
    ctx.setLineDash([]);
    labels.push({ id: t.id, visible, x: b[0], y: b[1], label: visible ? `${t.id}` : `${t.id} occluded` });
  }
  // Unoccluded targets' labels first: they keep their place above the box.
  labels.sort((a, b) => (b.visible - a.visible) || (a.y - b.y) || (a.x - b.x));
  placeLabels(ctx, labels, height);
  for (const it of labels) {
    const r = it.rect;
    ctx.fillStyle = it.visible ? 'rgba(0,0,0,0.6)' : 'rgba(0,0,0,0.45)';
    ctx.fillRect(r.x, r.y, r.w, r.h);
    ctx.fillStyle = it.visible ? '#fff' : '#ddd';
    ctx.fillText(it.label, r.x + 4, r.y + 17);
  }
  const health = (view.camera_health || [])[i];
  if (img && health && health.state === 'drifted') {
    // Its boxes are drawn where its calibration says: a knocked camera's miss the people.
    ctx.fillStyle = 'rgba(198,40,40,0.8)';
    ctx.fillRect(0, height - 40, width, 40);
    ctx.fillStyle = '#fff';
    ctx.font = 'bold 20px sans-serif';
    ctx.fillText(`DRIFTED: moved ${(health.moved_px || 0).toFixed(1)} px, left out of tracking`, 12, height - 13);
  }
  cam.labels = labels.map((it) => it.rect);
  cam.drawn = view.frame;
  cam.canvas.dataset.drawnFrame = String(view.frame);
  cam.canvas.dataset.hasImage = img ? '1' : '0';
  cam.canvas.dataset.hasMask = mask ? '1' : '0';
  cam.canvas.dataset.labels = JSON.stringify(cam.labels);
  if (zoomed === i) copyZoom();
}

function updateCameras(view) {
  cams.forEach((cam, i) => {
    const live = view.cameras_live[i] !== false;
    const name = scene.cameras[i].name;
    const why = (view.cameras_missing || [])[i];
    cam.caption.textContent = name;
    const health = (view.camera_health || [])[i];
    if (live && health && health.state !== 'ok') {
      const tag = document.createElement('span');
      tag.className = `health ${health.state}`;
      tag.textContent = health.state.toUpperCase();
      tag.title = health.reason || '';
      const why = document.createElement('span');
      why.className = 'health-reason';
      why.textContent = health.reason || '';
      cam.caption.append(' ', tag, ' ', why);
    }
    cam.caption.dataset.health = health ? health.state : '';
    if (!live) {
      const lost = document.createElement('span');
      lost.className = 'lost';
      lost.textContent = why ? `LOST: ${why}` : 'LOST';
      cam.caption.append(' ', lost);
    }
    if (cam.drawn === view.frame || cam.loading) return;
    if (!live) {
      drawCamera(i, null, view);
      return;
    }
    cam.loading = true;
    const load = (src) => new Promise((resolve) => {
      const im = new Image();
      im.onload = () => resolve(im);
      im.onerror = () => resolve(null);
      im.src = src;
    });
    const wantMask = layer('mask');
    Promise.all([
      load(`/api/camera/${i}.jpg?frame=${view.frame}`),
      wantMask ? load(`/api/mask/${i}.png?frame=${view.frame}`) : Promise.resolve(null),
    ]).then(([img, mask]) => {
      cam.loading = false;
      // Gone already (a newer frame set came first) or not there: the next poll asks again.
      if (img) drawCamera(i, img, view, mask);
    });
  });
}

// ---- floor, from above --------------------------------------------------------------

// The map frames the tracking area and the cameras, and the robot when it is near them.
const NEAR_M = 4;
function floorBounds() {
  const xs = [], ys = [];
  for (const v of scene.area_m) { xs.push(v[0]); ys.push(v[1]); }
  for (const c of scene.cameras) { xs.push(c.centre_m[0]); ys.push(c.centre_m[1]); }
  const [rx, ry] = scene.robot_m;
  const near = rx > Math.min(...xs) - NEAR_M && rx < Math.max(...xs) + NEAR_M &&
    ry > Math.min(...ys) - NEAR_M && ry < Math.max(...ys) + NEAR_M;
  if (near) {
    xs.push(rx - scene.radius_m, rx + scene.radius_m);
    ys.push(ry - scene.radius_m, ry + scene.radius_m);
  }
  const pad = 0.5;
  return [Math.min(...xs) - pad, Math.min(...ys) - pad, Math.max(...xs) + pad, Math.max(...ys) + pad];
}

// A round step for grid lines and ticks: the smallest of 0.5, 1, 2, 5, 10 m that leaves
// at least `min_px` pixels between lines.
function niceStep(scale, minPx) {
  for (const step of [0.5, 1, 2, 5, 10, 20]) if (step * scale >= minPx) return step;
  return 50;
}

// Margins of the floor map for its axes' labels, pixels.
const AXIS_PX = { left: 34, bottom: 40 };

function drawFloor(view, safety) {
  const canvas = $('floor');
  const ctx = canvas.getContext('2d');
  const [x0, y0, x1, y1] = floorBounds();
  const plotW = canvas.width - AXIS_PX.left, plotH = canvas.height - AXIS_PX.bottom;
  const s = Math.min(plotW / (x1 - x0), plotH / (y1 - y0));
  // World y points up on screen.
  const px = (x, y) => [AXIS_PX.left + (x - x0) * s, plotH - (y - y0) * s];
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = '#fafafa';
  ctx.fillRect(AXIS_PX.left, 0, plotW, plotH);
  // Grid and axes, metres.
  const step = niceStep(s, 40);
  const xEnd = x0 + plotW / s, yEnd = y0 + plotH / s;
  ctx.lineWidth = 1;
  ctx.font = '11px sans-serif';
  ctx.fillStyle = '#555';
  for (let x = Math.ceil(x0 / step) * step; x <= xEnd + 1e-9; x += step) {
    const [u] = px(x, 0);
    ctx.strokeStyle = Math.abs(x) < 1e-9 ? '#9aa' : '#e4e6ea';
    ctx.beginPath(); ctx.moveTo(u, 0); ctx.lineTo(u, plotH); ctx.stroke();
    // A tick's label stays inside the canvas: the last one is drawn leftwards.
    const label = `${+x.toFixed(1)}`;
    const half = ctx.measureText(label).width / 2;
    ctx.textAlign = u + half > canvas.width - 1 ? 'right' : 'center';
    ctx.fillText(label, ctx.textAlign === 'right' ? canvas.width - 1 : u, plotH + 13);
  }
  for (let y = Math.ceil(y0 / step) * step; y <= yEnd + 1e-9; y += step) {
    const [, v] = px(0, y);
    ctx.strokeStyle = Math.abs(y) < 1e-9 ? '#9aa' : '#e4e6ea';
    ctx.beginPath(); ctx.moveTo(AXIS_PX.left, v); ctx.lineTo(canvas.width, v); ctx.stroke();
    ctx.textAlign = 'right';
    ctx.fillText(`${+y.toFixed(1)}`, AXIS_PX.left - 4, v + 4);
  }
  ctx.textAlign = 'center';
  ctx.fillText('x m', AXIS_PX.left + plotW / 2, plotH + 27);
  ctx.save();
  ctx.translate(10, plotH / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.fillText('y m', 0, 0);
  ctx.restore();
  ctx.textAlign = 'left';
  ctx.strokeStyle = '#888';
  ctx.strokeRect(AXIS_PX.left + 0.5, 0.5, plotW - 1, plotH - 1);
  ctx.save();
  ctx.beginPath();
  ctx.rect(AXIS_PX.left, 0, plotW, plotH);
  ctx.clip();
  const g = scene.grid, occ = view.occupancy;
  let occupied = 0;
  if (layer('occupancy') && occ && occ.cols === g.cols) {
    for (let r = 0; r < occ.rows; r++) {
      for (let c = 0; c < occ.cols; c++) {
        const p = occ.percent[r * occ.cols + c];
        if (p <= 0) continue;
        occupied++;
        const [u, v] = px(g.origin_m[0] + c * g.cell_m, g.origin_m[1] + (r + 1) * g.cell_m);
        ctx.fillStyle = `rgba(46,125,50,${Math.min(1, p / 100)})`;
        ctx.fillRect(u, v, g.cell_m * s + 0.5, g.cell_m * s + 0.5);
      }
    }
  }
  ctx.strokeStyle = '#333';
  ctx.lineWidth = 2;
  ctx.beginPath();
  scene.area_m.forEach((v, k) => { const [u, w] = px(v[0], v[1]); k ? ctx.lineTo(u, w) : ctx.moveTo(u, w); });
  ctx.closePath();
  ctx.stroke();
  // The origin: a cross with the axes' directions.
  const [ou, ov] = px(0, 0);
  ctx.strokeStyle = '#37474f';
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  ctx.moveTo(ou, ov); ctx.lineTo(ou + 22, ov);
  ctx.moveTo(ou, ov); ctx.lineTo(ou, ov - 22);
  ctx.stroke();
  ctx.beginPath(); ctx.arc(ou, ov, 3, 0, 2 * Math.PI); ctx.fillStyle = '#37474f'; ctx.fill();
  ctx.font = '11px sans-serif';
  ctx.fillText('x', ou + 24, ov + 4);
  ctx.fillText('y', ou - 3, ov - 25);
  ctx.fillText('(0, 0)', ou + 4, ov + 13);
  const [ru, rv] = px(scene.robot_m[0], scene.robot_m[1]);
  ctx.beginPath();
  ctx.arc(ru, rv, scene.radius_m * s, 0, 2 * Math.PI);
  ctx.fillStyle = safety.stop ? 'rgba(198,40,40,0.15)' : 'rgba(46,125,50,0.08)';
  ctx.fill();
  ctx.strokeStyle = '#c62828';
  ctx.stroke();
  ctx.fillStyle = '#1d1f23';
  ctx.font = '12px sans-serif';
  if (ru >= AXIS_PX.left && ru <= canvas.width && rv >= 0 && rv <= plotH) {
    ctx.fillRect(ru - 7, rv - 7, 14, 14);
    ctx.fillText('robot', ru + 9, rv + 4);
  } else {
    ctx.fillText(`robot off the map at (${scene.robot_m[0].toFixed(1)}, ${scene.robot_m[1].toFixed(1)}) m`, AXIS_PX.left + 8, 16);
  }
  ctx.fillStyle = '#1565c0';
  for (const c of scene.cameras) {
    const [u, v] = px(c.centre_m[0], c.centre_m[1]);
    ctx.fillRect(u - 4, v - 4, 8, 8);
    ctx.fillText(c.name, u + 6, v + 12);
  }
  const truth = view.truth;
  if (truth && layer('truth')) {
    ctx.lineWidth = 2;
    ctx.font = '11px sans-serif';
    for (const p of truth.people) {
      const [u, v] = px(p.position_m[0], p.position_m[1]);
      ctx.strokeStyle = '#546e7a';
      ctx.strokeRect(u - 9, v - 9, 18, 18);
      ctx.fillStyle = '#546e7a';
      ctx.fillText(`gt ${p.id}`, u - 9, v + 21);
    }
  }
  for (const t of view.targets) {
    ctx.strokeStyle = colour(t.id);
    ctx.lineWidth = 2;
    if (layer('trails')) {
      ctx.beginPath();
      t.trail_m.forEach((p, k) => { const [u, v] = px(p[0], p[1]); k ? ctx.lineTo(u, v) : ctx.moveTo(u, v); });
      ctx.stroke();
    }
    const [u, v] = px(t.position_m[0], t.position_m[1]);
    const [vu, vv] = px(t.position_m[0] + t.velocity_m_s[0], t.position_m[1] + t.velocity_m_s[1]);
    ctx.beginPath();
    ctx.moveTo(u, v);
    ctx.lineTo(vu, vv);
    ctx.stroke();
    ctx.beginPath();
    ctx.arc(u, v, 7, 0, 2 * Math.PI);
    ctx.fillStyle = colour(t.id);
    ctx.fill();
  }
  // The targets' IDs last, above and right of the truth's squares (18 px) and over a
  // white halo, so that neither a square, a trail nor another target hides them.
  ctx.font = 'bold 13px sans-serif';
  ctx.lineWidth = 3;
  ctx.strokeStyle = '#fff';
  ctx.fillStyle = '#000';
  for (const t of view.targets) {
    const [u, v] = px(t.position_m[0], t.position_m[1]);
    ctx.strokeText(String(t.id), u + 11, v - 11);
    ctx.fillText(String(t.id), u + 11, v - 11);
  }
  ctx.restore();
  // Scale bar, under the plot's right end.
  const bar = niceStep(s, 60);
  const bx = canvas.width - 8 - bar * s, by = canvas.height - 3;
  ctx.strokeStyle = '#1d1f23';
  ctx.lineWidth = 2;
  ctx.beginPath();
  ctx.moveTo(bx, by - 4); ctx.lineTo(bx, by); ctx.lineTo(bx + bar * s, by); ctx.lineTo(bx + bar * s, by - 4);
  ctx.stroke();
  ctx.fillStyle = '#1d1f23';
  ctx.font = '11px sans-serif';
  ctx.textAlign = 'center';
  ctx.fillText(`${bar} m`, bx + (bar * s) / 2, by - 6);
  ctx.textAlign = 'left';
  canvas.dataset.occupancyCells = String(occupied);
  canvas.dataset.trailsDrawn = String(layer('trails') ? view.targets.length : 0);
  canvas.dataset.truthDrawn = String(truth && layer('truth') ? truth.people.length : 0);
}

// ---- 3D view: a wireframe under a perspective camera orbiting the area ---------------

const orbit = { yaw: -0.6, pitch: 0.6, distance: 0 };

function setupOrbit() {
  const canvas = $('scene3d');
  const [x0, y0, x1, y1] = floorBounds();
  orbit.distance = 1.15 * Math.hypot(x1 - x0, y1 - y0);
  let drag = null;
  canvas.onmousedown = (e) => { drag = [e.clientX, e.clientY]; };
  window.addEventListener('mouseup', () => { drag = null; });
  window.addEventListener('mousemove', (e) => {
    if (!drag) return;
    orbit.yaw -= (e.clientX - drag[0]) * 0.01;
    orbit.pitch = Math.max(0.05, Math.min(1.5, orbit.pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    if (state) draw3d(state.view);
  });
  canvas.onwheel = (e) => {
    e.preventDefault();
    orbit.distance *= e.deltaY > 0 ? 1.1 : 0.9;
    if (state) draw3d(state.view);
  };
}

function projector(canvas) {
  const [x0, y0, x1, y1] = floorBounds();
  const c = [(x0 + x1) / 2, (y0 + y1) / 2, 0.8];
  const eye = [
    c[0] + orbit.distance * Math.cos(orbit.pitch) * Math.cos(orbit.yaw),
    c[1] + orbit.distance * Math.cos(orbit.pitch) * Math.sin(orbit.yaw),
    c[2] + orbit.distance * Math.sin(orbit.pitch),
  ];
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const norm = (a) => { const n = Math.hypot(...a); return [a[0] / n, a[1] / n, a[2] / n]; };
  const f = norm(sub(c, eye));
  const r = norm(cross(f, [0, 0, 1]));
  const u = cross(r, f);
  const focal = canvas.width * 1.2;
  return (p) => {
    const d = sub(p, eye);
    const z = dot(d, f);
    if (z < 0.1) return null;
    return [canvas.width / 2 + (focal * dot(d, r)) / z, canvas.height / 2 - (focal * dot(d, u)) / z];
  };
}

function polyline(ctx, project, points, close) {
  const px = points.map(project);
  if (px.some((p) => !p)) return;
  ctx.beginPath();
  px.forEach((p, k) => (k ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
  if (close) ctx.closePath();
  ctx.stroke();
}

function draw3d(view) {
  const canvas = $('scene3d');
  const ctx = canvas.getContext('2d');
  const project = projector(canvas);
  ctx.fillStyle = '#f7f8fa';
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.lineWidth = 1;
  ctx.strokeStyle = '#bbb';
  const [x0, y0, x1, y1] = floorBounds();
  for (let x = Math.ceil(x0); x <= x1; x++) polyline(ctx, project, [[x, y0, 0], [x, y1, 0]]);
  for (let y = Math.ceil(y0); y <= y1; y++) polyline(ctx, project, [[x0, y, 0], [x1, y, 0]]);
  ctx.strokeStyle = '#333';
  ctx.lineWidth = 2;
  polyline(ctx, project, scene.area_m.map((v) => [v[0], v[1], 0]), true);
  ctx.strokeStyle = '#c62828';
  const ring = [];
  for (let k = 0; k < 48; k++) {
    const a = (k / 48) * 2 * Math.PI;
    ring.push([scene.robot_m[0] + scene.radius_m * Math.cos(a), scene.robot_m[1] + scene.radius_m * Math.sin(a), 0]);
  }
  polyline(ctx, project, ring, true);
  ctx.strokeStyle = '#1565c0';
  ctx.fillStyle = '#1565c0';
  ctx.font = '12px sans-serif';
  const labels = [];
  for (const cam of scene.cameras) {
    for (const corner of cam.frustum_m) polyline(ctx, project, [cam.centre_m, corner]);
    polyline(ctx, project, cam.frustum_m, true);
    // The name goes behind the camera, on the side away from its frustum on screen, so
    // that it lies across none of its lines.
    const p = project(cam.centre_m);
    const corners = cam.frustum_m.map(project);
    if (!p || corners.some((q) => !q)) continue;
    let [du, dv] = [0, 0];
    for (const q of corners) { du += q[0] / corners.length; dv += q[1] / corners.length; }
    [du, dv] = [p[0] - du, p[1] - dv];
    const n = Math.hypot(du, dv) || 1;
    labels.push([cam.name, p[0] + (14 * du) / n, p[1] + (14 * dv) / n + 4, du < 0 ? 'right' : 'left']);
  }
  ctx.lineWidth = 3;
  ctx.strokeStyle = '#f7f8fa';
  for (const [name, u, v, align] of labels) {
    // Kept inside the canvas where a camera stands near its edge.
    const w = ctx.measureText(name).width;
    const left = Math.max(2, Math.min(canvas.width - w - 2, align === 'right' ? u - w : u));
    ctx.strokeText(name, left, v);
    ctx.fillText(name, left, v);
  }
  ctx.lineWidth = 2;
  const [w, d, h] = scene.shape_m;
  for (const t of view.targets) {
    const [x, y, z] = t.position_m;
    const c = (sx, sy, sz) => [x + (sx * w) / 2, y + (sy * d) / 2, z + sz * h];
    ctx.strokeStyle = colour(t.id);
    polyline(ctx, project, [c(-1, -1, 0), c(1, -1, 0), c(1, 1, 0), c(-1, 1, 0)], true);
    polyline(ctx, project, [c(-1, -1, 1), c(1, -1, 1), c(1, 1, 1), c(-1, 1, 1)], true);
    for (const [sx, sy] of [[-1, -1], [1, -1], [1, 1], [-1, 1]]) polyline(ctx, project, [c(sx, sy, 0), c(sx, sy, 1)]);
    const top = project(c(0, 0, 1.1));
    if (top) {
      ctx.fillStyle = colour(t.id);
      ctx.font = 'bold 13px sans-serif';
      ctx.fillText(String(t.id), top[0] - 4, top[1]);
    }
  }
}

// ---- tables and status --------------------------------------------------------------

const fixed = (x, n) => (typeof x === 'number' ? x.toFixed(n) : '-');

function updateTargets(view, selected, selection) {
  const body = $('targets').tBodies[0];
  const ids = view.targets.map((t) => t.id).join(',');
  if (ids !== tableIds) {
    body.innerHTML = '';
    for (const t of view.targets) {
      const row = body.insertRow();
      row.className = 'target';
      row.dataset.id = String(t.id);
      for (let k = 0; k < 9; k++) row.insertCell();
      const box = document.createElement('input');
      box.type = 'checkbox';
      box.className = 'select';
      box.dataset.id = String(t.id);
      box.onchange = () => control('select', { id: t.id, selected: box.checked });
      row.insertCell().append(box);
    }
    tableIds = ids;
  }
  $('target-count').textContent = String(view.targets.length);
  view.targets.forEach((t, k) => {
    const cells = body.rows[k].cells;
    cells[0].innerHTML = `<span class="swatch" style="background:${colour(t.id)}"></span>${t.id}`;
    cells[1].textContent = t.position_m[0].toFixed(2);
    cells[2].textContent = t.position_m[1].toFixed(2);
    cells[3].textContent = Math.hypot(t.velocity_m_s[0], t.velocity_m_s[1]).toFixed(2);
    cells[4].textContent = scene.cameras.filter((_, i) => t.visible[i]).map((c) => c.name).join(' ');
    cells[5].textContent = t.coasting ? 'coasting' : fixed(t.likelihood, 3);
    cells[5].className = 'likelihood';
    cells[6].textContent = fixed(t.bhattacharyya, 2);
    cells[6].className = 'bhattacharyya';
    cells[7].textContent = fixed(t.fill, 2);
    cells[7].className = 'fill';
    cells[8].textContent = Object.entries(t.cue_scores || {}).map(([c, v]) => `${c} ${v.toFixed(2)}`).join(' · ');
    cells[8].className = 'cues';
    const box = cells[9].firstChild;
    if (document.activeElement !== box) box.checked = selected.includes(t.id);
  });
  // The selection's mode: all targets (new ones included), or the listed ones only.
  const all = selection === 'all';
  if (document.activeElement !== $('mode-all') && document.activeElement !== $('mode-these')) {
    $('mode-all').checked = all;
    $('mode-these').checked = !all;
  }
  const label = $('selection-label');
  label.dataset.mode = all ? 'all' : 'these';
  label.className = all ? 'mode-all' : 'mode-these';
  label.textContent = all
    ? 'the robot considers every target, including those registered from now on'
    : `the robot considers only the ticked targets (${Array.isArray(selection) ? selection.length : 0}); a newly registered target is NOT selected until ticked`;
}

function updateTruth(truth) {
  const box = $('truth');
  box.hidden = !truth;
  if (!truth) return;
  $('truth-position').textContent = `frame ${truth.frame_in_loop + 1} / ${truth.frames_per_loop}, loop ${truth.pass}`;
  const pct = (x) => (typeof x === 'number' ? x.toFixed(3) : '-');
  $('mota').textContent = pct(truth.score.mota);
  $('idf1').textContent = pct(truth.score.idf1);
  $('truth-counts').textContent = `${truth.people.length} people, ${truth.score.misses} misses, ${truth.score.false_positives} false positives, ${truth.score.id_switches} ID switches this loop`;
  const last = truth.last_pass;
  $('last-pass').textContent = last ? `last loop: MOTA ${pct(last.mota)}, IDF1 ${pct(last.idf1)}` : '';
}

function updateBackground(bg) {
  const text = $('background-state');
  $('revert').disabled = !(bg && bg.can_revert);
  if (!bg) { text.textContent = ''; return; }
  text.dataset.fingerprint = bg.fingerprint;
  text.dataset.source = bg.source;
  if (bg.source === 'trained') {
    const kept = bg.kept_percent.map((p) => `${p.toFixed(0)}%`).join(' / ');
    text.textContent = `background: trained from ${bg.frames} frame sets; kept from the previous model where targets stood: ${kept}`;
  } else if (bg.source === 'reverted') {
    text.textContent = 'background: the previous model restored';
  } else {
    text.textContent = 'background: the one the tracker started with';
  }
}

// The hazards present now and the one that latched the stop are told apart: the latch's
// cause may have gone long ago while another hazard is present.
// A cell starts stopped: the stop latched at start-up holds until an operator arms it.
const START_LATCH = 'no frame set yet';

function safetyText(safety) {
  if (!safety.stop) return 'CLEAR: no one within the safety radius';
  const now = safety.hazards.length ? safety.hazards.join('; ') : 'no hazard';
  if (safety.reason === START_LATCH) {
    return `ROBOT STOP: the cell starts stopped; Reset (with the control token) arms it | now ${now} | reset needs ${safety.reset_needs}`;
  }
  return `ROBOT STOP: now ${now} | latched by: ${safety.reason} | reset needs ${safety.reset_needs}`;
}

function updateStatus(s) {
  const v = s.view;
  $('frame').textContent = String(v.frame);
  // A stopped tracker processes nothing: its last rate would mislead.
  $('fps').textContent = s.running ? v.fps.toFixed(1) : '-';
  $('run-state').textContent = s.running ? 'running' : 'stopped';
  $('backend').textContent = s.backend;
  const banner = $('safety');
  banner.className = 'banner ' + (s.safety.stop ? 'stop' : 'clear');
  banner.textContent = safetyText(s.safety);
  const notice = $('notice');
  notice.hidden = !s.notice;
  notice.textContent = s.notice || '';
  const tr = s.training;
  const progress = $('train-progress');
  if (tr.state === 'collecting') {
    progress.max = tr.total;
    progress.value = tr.done;
    $('train-state').textContent = `collecting ${tr.done}/${tr.total}`;
  } else if (tr.state === 'fitting') {
    progress.removeAttribute('value');
    $('train-state').textContent = `fitting the model to ${tr.total} frame sets`;
  } else if (tr.state === 'done') {
    progress.max = 1;
    progress.value = 1;
    $('train-state').textContent = `trained from ${tr.frames} frame sets`;
  } else if (tr.state === 'failed') {
    $('train-state').textContent = `training failed: ${tr.message}`;
  }
  const rows = Object.entries(v.stage_ms).map(([k, ms]) => `<tr><td>${k}</td><td>${ms.toFixed(2)} ms</td></tr>`);
  $('timings').tBodies[0].innerHTML = rows.join('');
  const cues = Object.entries(v.cue_weights || {}).map(([k, w]) => `<tr><td>${k}</td><td>${w.toFixed(2)}</td></tr>`);
  $('cue-weights').tBodies[0].innerHTML = cues.join('');
  // Adaptive fusion: per camera, each cue's class and weight; a dropped cue is struck out.
  const ratings = v.cue_ratings || [];
  const names = ratings.length ? Object.keys(ratings[0]) : [];
  $('cue-ratings').tHead.innerHTML = ratings.length
    ? `<tr><th>camera</th>${names.map((n) => `<th>${n}</th>`).join('')}</tr>` : '';
  $('cue-ratings').tBodies[0].innerHTML = ratings.length
    ? ratings.map((cues, i) => {
      const camera = (scene && scene.cameras[i]) ? scene.cameras[i].name : `camera ${i}`;
      const cells = names.map((n) => {
        const r = cues[n];
        const cls = r.weight > 0 ? 'live' : 'dropped';
        return `<td class="${cls}" title="weight ${r.weight.toFixed(2)}">${r.class || '-'}</td>`;
      });
      return `<tr><td>${camera}</td>${cells.join('')}</tr>`;
    }).join('') + (v.all_cues_dropped ? '<tr><td colspan="5">every cue dropped: targets coast</td></tr>' : '')
    : '<tr><td>fixed weights (adaptive fusion off)</td></tr>';
}

async function poll() {
  try {
    const r = await fetch('/api/state');
    state = await r.json();
    $('connection').textContent = 'connected';
    updateStatus(state);
    updateTargets(state.view, state.selected, state.selection);
    updateTruth(state.view.truth);
    updateBackground(state.background);
    updateCameras(state.view);
    drawFloor(state.view, state.safety);
    draw3d(state.view);
    document.body.dataset.frame = String(state.view.frame);
  } catch (e) {
    $('connection').textContent = 'disconnected';
  }
  setTimeout(poll, POLL_MS);
}

(async function init() {
  for (;;) {
    try {
      scene = await (await fetch('/api/scene')).json();
      break;
    } catch (e) {
      $('connection').textContent = 'disconnected';
      await new Promise((r) => setTimeout(r, 1000));
    }
  }
  buildCameras();
  setupOrbit();
  poll();
})();
