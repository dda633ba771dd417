// cuetrack's GUI: polls /api/state, loads each camera's latest frame when the frame set
// changes, and draws the camera views, the floor and the 3D scene. Controls POST to
// /api/<action> with the control token in the X-Cuetrack-Token header.
'use strict';

const $ = (id) => document.getElementById(id);
const POLL_MS = 150;
let scene = null;
let state = null;
const cams = []; // per camera: {canvas, ctx, caption, drawn, loading}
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

async function control(action, body) {
  $('message').textContent = '';
  try {
    const r = await fetch('/api/' + action, {
      method: 'POST',
      headers: { 'Content-Type': 'application/json', 'X-Cuetrack-Token': $('token').value },
      body: JSON.stringify(body || {}),
    });
    const reply = await r.json();
    if (!r.ok) $('message').textContent = reply.error || r.statusText;
    return r.ok;
  } catch (e) {
    $('message').textContent = String(e);
    return false;
  }
}

$('start').onclick = () => control('start');
$('stop').onclick = () => control('stop');
$('reset').onclick = () => control('reset');
$('select-all').onclick = () => control('select', { ids: 'all' });
$('train').onclick = () => control('train', { frames: Number($('train-frames').value) });

function buildCameras() {
  const box = $('cameras');
  scene.cameras.forEach((c, i) => {
    const fig = document.createElement('figure');
    const canvas = document.createElement('canvas');
    canvas.className = 'camera';
    canvas.width = c.width_px;
    canvas.height = c.height_px;
    canvas.dataset.camera = String(i);
    const caption = document.createElement('figcaption');
    fig.append(canvas, caption);
    box.append(fig);
    cams.push({ canvas, ctx: canvas.getContext('2d'), caption, drawn: -1, loading: false });
  });
}

function drawCamera(i, img, view) {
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
  ctx.lineWidth = 3;
  ctx.font = 'bold 18px sans-serif';
  for (const t of view.targets) {
    const b = t.boxes_px[i];
    if (!b) continue;
    const visible = t.visible[i];
    ctx.strokeStyle = visible ? colour(t.id) : 'rgba(220,220,220,0.9)';
    ctx.setLineDash(visible ? [] : [8, 6]);
    ctx.strokeRect(b[0], b[1], b[2] - b[0], b[3] - b[1]);
    ctx.setLineDash([]);
    const label = visible ? `${t.id}` : `${t.id} occluded`;
    ctx.fillStyle = 'rgba(0,0,0,0.6)';
    ctx.fillRect(b[0], b[1] - 22, ctx.measureText(label).width + 8, 22);
    ctx.fillStyle = visible ? '#fff' : '#ddd';
    ctx.fillText(label, b[0] + 4, b[1] - 5);
  }
  cam.drawn = view.frame;
  cam.canvas.dataset.drawnFrame = String(view.frame);
  cam.canvas.dataset.hasImage = img ? '1' : '0';
}

function updateCameras(view) {
  cams.forEach((cam, i) => {
    const live = view.cameras_live[i] !== false;
    const name = scene.cameras[i].name;
    const why = (view.cameras_missing || [])[i];
    cam.caption.textContent = name;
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
    const img = new Image();
    img.onload = () => { cam.loading = false; drawCamera(i, img, view); };
    // Gone already (a newer frame set came first) or not there: the next poll asks again.
    img.onerror = () => { cam.loading = false; };
    img.src = `/api/camera/${i}.jpg?frame=${view.frame}`;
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

function drawFloor(view, safety) {
  const canvas = $('floor');
  const ctx = canvas.getContext('2d');
  const [x0, y0, x1, y1] = floorBounds();
  const s = Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
  // World y points up on screen.
  const px = (x, y) => [(x - x0) * s, canvas.height - (y - y0) * s];
  ctx.fillStyle = '#fafafa';
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const g = scene.grid, occ = view.occupancy;
  if (occ && occ.cols === g.cols) {
    for (let r = 0; r < occ.rows; r++) {
      for (let c = 0; c < occ.cols; c++) {
        const p = occ.percent[r * occ.cols + c];
        if (p <= 0) continue;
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
  const [ru, rv] = px(scene.robot_m[0], scene.robot_m[1]);
  ctx.beginPath();
  ctx.arc(ru, rv, scene.radius_m * s, 0, 2 * Math.PI);
  ctx.fillStyle = safety.stop ? 'rgba(198,40,40,0.15)' : 'rgba(46,125,50,0.08)';
  ctx.fill();
  ctx.strokeStyle = '#c62828';
  ctx.stroke();
  ctx.fillStyle = '#1d1f23';
  ctx.font = '12px sans-serif';
  if (ru >= 0 && ru <= canvas.width && rv >= 0 && rv <= canvas.height) {
    ctx.fillRect(ru - 7, rv - 7, 14, 14);
    ctx.fillText('robot', ru + 9, rv + 4);
  } else {
    ctx.fillText(`robot off the map at (${scene.robot_m[0].toFixed(1)}, ${scene.robot_m[1].toFixed(1)}) m`, 8, 16);
  }
  ctx.fillStyle = '#1565c0';
  for (const c of scene.cameras) {
    const [u, v] = px(c.centre_m[0], c.centre_m[1]);
    ctx.fillRect(u - 4, v - 4, 8, 8);
    ctx.fillText(c.name, u + 6, v + 12);
  }
  for (const t of view.targets) {
    ctx.strokeStyle = colour(t.id);
    ctx.lineWidth = 2;
    ctx.beginPath();
    t.trail_m.forEach((p, k) => { const [u, v] = px(p[0], p[1]); k ? ctx.lineTo(u, v) : ctx.moveTo(u, v); });
    ctx.stroke();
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
    ctx.fillStyle = '#000';
    ctx.font = 'bold 13px sans-serif';
    ctx.fillText(String(t.id), u + 9, v - 6);
  }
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
  for (const cam of scene.cameras) {
    for (const corner of cam.frustum_m) polyline(ctx, project, [cam.centre_m, corner]);
    polyline(ctx, project, cam.frustum_m, true);
    const p = project(cam.centre_m);
    if (p) ctx.fillText(cam.name, p[0] + 4, p[1] - 4);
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

function updateTargets(view, selected) {
  const body = $('targets').tBodies[0];
  const ids = view.targets.map((t) => t.id).join(',');
  if (ids !== tableIds) {
    body.innerHTML = '';
    for (const t of view.targets) {
      const row = body.insertRow();
      row.className = 'target';
      row.dataset.id = String(t.id);
      for (let k = 0; k < 5; k++) row.insertCell();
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
    const box = cells[5].firstChild;
    if (document.activeElement !== box) box.checked = selected.includes(t.id);
  });
}

// The hazards present now and the one that latched the stop are told apart: the latch's
// cause may have gone long ago while another hazard is present.
function safetyText(safety) {
  if (!safety.stop) return 'CLEAR: no one within the safety radius';
  const now = safety.hazards.length ? safety.hazards.join('; ') : 'no hazard';
  return `ROBOT STOP: now ${now} | latched by: ${safety.reason} | reset needs ${safety.reset_needs}`;
}

function updateStatus(s) {
  const v = s.view;
  $('frame').textContent = String(v.frame);
  $('fps').textContent = v.fps.toFixed(1);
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
    updateTargets(state.view, state.selected);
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
