// motionreg viewer: a small self-contained 3D stick-figure player on a 2D canvas.
// World frame: Z up, X right, Y forward; metres. No network, no dependencies.
(function () {
  "use strict";

  var DATA = JSON.parse(document.getElementById("motionreg-data").textContent);
  var SCALE = DATA.scale;
  var canvas = document.getElementById("view");
  var ctx = canvas.getContext("2d");
  var body = document.body;

  // ------------------------------------------------------------ decode data
  var motions = DATA.motions.map(function (m) {
    var n = m.pos.length;
    var p = new Float64Array(n);
    for (var i = 0; i < n; i++) {
      var v = m.pos[i];
      p[i] = v === null ? NaN : v * SCALE;
    }
    return {
      label: m.label, color: m.color, times: m.times, nf: m.n_frames, nm: m.n_markers,
      links: m.links, pos: p, off: m.offset, cur: new Float64Array(m.n_markers * 3), frame: 0
    };
  });
  var targets = DATA.targets.map(function (t) {
    return [t[0] * SCALE, t[1] * SCALE, t[2] * SCALE];
  });

  // ---------------------------------------------------------- scene extent
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  function grow(x, y, z) {
    if (!(isFinite(x) && isFinite(y) && isFinite(z))) return;
    if (x < lo[0]) lo[0] = x; if (y < lo[1]) lo[1] = y; if (z < lo[2]) lo[2] = z;
    if (x > hi[0]) hi[0] = x; if (y > hi[1]) hi[1] = y; if (z > hi[2]) hi[2] = z;
  }
  motions.forEach(function (m) {
    for (var i = 0; i < m.pos.length; i += 3) {
      grow(m.pos[i] + m.off[0], m.pos[i + 1] + m.off[1], m.pos[i + 2] + m.off[2]);
    }
  });
  targets.forEach(function (t) { grow(t[0], t[1], t[2]); });
  if (!isFinite(lo[0])) { lo = [-0.5, -0.5, 0]; hi = [0.5, 0.5, 1]; }
  var floorZ = DATA.floor_z;
  if (floorZ === null) floorZ = lo[2] >= -0.05 ? 0 : lo[2];
  var center = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (Math.max(hi[2], floorZ) + Math.min(lo[2], floorZ)) / 2];
  var radius = 0.5 * Math.sqrt(Math.pow(hi[0] - lo[0], 2) + Math.pow(hi[1] - lo[1], 2) +
    Math.pow(Math.max(hi[2], floorZ) - Math.min(lo[2], floorZ), 2));
  if (!(radius > 0.05)) radius = 0.5;

  // Floor grid covering the data with a margin, on a "nice" spacing.
  var span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 0.5);
  var step = span > 6 ? 1 : span > 2.5 ? 0.5 : span > 1 ? 0.25 : 0.1;
  var g0 = [Math.floor((lo[0] - 0.3 * span) / step) * step, Math.floor((lo[1] - 0.3 * span) / step) * step];
  var g1 = [Math.ceil((hi[0] + 0.3 * span) / step) * step, Math.ceil((hi[1] + 0.3 * span) / step) * step];

  // ---------------------------------------------------------------- camera
  var FOV = 40 * Math.PI / 180;
  var DEG = Math.PI / 180;
  var cam = {};
  function resetView() {
    cam.azim = DATA.view.azim * DEG;
    cam.elev = DATA.view.elev * DEG;
    cam.dist = 1.15 * radius / Math.sin(FOV / 2);
    cam.target = center.slice();
  }
  resetView();
  var basis = null, eye = null, focal = 1, W = 1, H = 1;

  function setupCamera() {
    var ce = Math.cos(cam.elev), se = Math.sin(cam.elev);
    var ca = Math.cos(cam.azim), sa = Math.sin(cam.azim);
    var dir = [ce * ca, ce * sa, se];                        // from target to eye
    eye = [cam.target[0] + cam.dist * dir[0], cam.target[1] + cam.dist * dir[1], cam.target[2] + cam.dist * dir[2]];
    var f = [-dir[0], -dir[1], -dir[2]];                     // viewing direction
    var r = [f[1], -f[0], 0];                                // f x z_up
    var rn = Math.hypot(r[0], r[1]);
    if (rn < 1e-9) { r = [-sa, ca, 0]; rn = 1; }            // straight down / up
    r = [r[0] / rn, r[1] / rn, 0];
    var u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
    basis = [r, u, f];
    focal = 0.5 * Math.min(W, H) / Math.tan(FOV / 2);
  }

  // World point -> [screen x, screen y, depth] or null when behind the eye.
  function project(x, y, z) {
    if (!(isFinite(x) && isFinite(y) && isFinite(z))) return null;
    var vx = x - eye[0], vy = y - eye[1], vz = z - eye[2];
    var r = basis[0], u = basis[1], f = basis[2];
    var d = vx * f[0] + vy * f[1] + vz * f[2];
    if (d < 1e-3) return null;
    var sx = vx * r[0] + vy * r[1] + vz * r[2];
    var sy = vx * u[0] + vy * u[1] + vz * u[2];
    return [W / 2 + focal * sx / d, H / 2 - focal * sy / d, d];
  }

  // ----------------------------------------------------------------- clock
  var tmin = DATA.tmin, tmax = DATA.tmax, dt = DATA.dt;
  var nSteps = Math.max(0, Math.round((tmax - tmin) / dt));
  var scrub = document.getElementById("scrub");
  scrub.max = String(nSteps);
  var state = { t: tmin, playing: true, speed: 1, loop: true, last: null };

  function frameAt(times, t) {
    // Largest k with times[k] <= t (0 before the start), by bisection.
    var a = 0, b = times.length - 1;
    if (t <= times[0]) return 0;
    if (t >= times[b]) return b;
    while (b - a > 1) {
      var mid = (a + b) >> 1;
      if (times[mid] <= t) a = mid; else b = mid;
    }
    return a;
  }

  function pose(m, t) {
    // Positions at clock time t: linear interpolation between the bracketing frames,
    // holding the first / last frame outside the motion's own time range.
    var k = frameAt(m.times, t), nm3 = m.nm * 3, P = m.pos, out = m.cur;
    var k1 = Math.min(k + 1, m.nf - 1);
    var a = 0;
    if (k1 > k) a = Math.min(1, Math.max(0, (t - m.times[k]) / (m.times[k1] - m.times[k])));
    if (a < 1e-9) a = 0; else if (a > 1 - 1e-9) a = 1;  // on a frame, up to rounding
    var b0 = k * nm3, b1 = k1 * nm3;
    if (a === 0) for (var i = 0; i < nm3; i++) out[i] = P[b0 + i];
    else if (a === 1) for (var i1 = 0; i1 < nm3; i1++) out[i1] = P[b1 + i1];
    else for (var i2 = 0; i2 < nm3; i2++) out[i2] = P[b0 + i2] * (1 - a) + P[b1 + i2] * a;
    m.frame = a > 0.5 ? k1 : k;
    return out;
  }

  // ------------------------------------------------------------------- draw
  function line(p, q) {
    ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
  }

  function drawGrid() {
    ctx.lineWidth = 1;
    ctx.strokeStyle = "#d8d8d8";
    var x, y, p, q;
    for (x = g0[0]; x <= g1[0] + 1e-9; x += step) {
      p = project(x, g0[1], floorZ); q = project(x, g1[1], floorZ);
      if (p && q) line(p, q);
    }
    for (y = g0[1]; y <= g1[1] + 1e-9; y += step) {
      p = project(g0[0], y, floorZ); q = project(g1[0], y, floorZ);
      if (p && q) line(p, q);
    }
    // Axes at the origin: X red, Y green, Z blue (0.2 m or one grid step).
    var L = Math.max(step, 0.2), o = project(0, 0, floorZ);
    if (!o) return;
    var axes = [[L, 0, 0, "#d62728", "X"], [0, L, 0, "#2ca02c", "Y"], [0, 0, L, "#1f77b4", "Z"]];
    ctx.lineWidth = 2;
    ctx.font = "11px sans-serif";
    axes.forEach(function (a) {
      var e = project(a[0], a[1], floorZ + a[2]);
      if (!e) return;
      ctx.strokeStyle = a[3]; line(o, e);
      ctx.fillStyle = a[3]; ctx.fillText(a[4], e[0] + 3, e[1] - 3);
    });
  }

  function draw() {
    var dpr = window.devicePixelRatio || 1;
    var cw = canvas.clientWidth || window.innerWidth, ch = canvas.clientHeight || window.innerHeight;
    if (canvas.width !== Math.round(cw * dpr) || canvas.height !== Math.round(ch * dpr)) {
      canvas.width = Math.round(cw * dpr); canvas.height = Math.round(ch * dpr);
    }
    W = cw; H = ch;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, W, H);
    setupCamera();
    drawGrid();

    // Collect segments and points of every motion, then paint far to near.
    var prims = [];
    motions.forEach(function (m) {
      var X = pose(m, state.t), o = m.off, pts = new Array(m.nm);
      for (var j = 0; j < m.nm; j++) {
        pts[j] = project(X[3 * j] + o[0], X[3 * j + 1] + o[1], X[3 * j + 2] + o[2]);
        if (pts[j]) prims.push({ d: pts[j][2], kind: 0, p: pts[j], c: m.color });
      }
      m.links.forEach(function (l) {
        var p = pts[l[0]], q = pts[l[1]];
        if (p && q) prims.push({ d: 0.5 * (p[2] + q[2]) + 1e-6, kind: 1, p: p, q: q, c: m.color });
      });
    });
    targets.forEach(function (t) {
      var p = project(t[0], t[1], t[2]);
      if (p) prims.push({ d: p[2], kind: 2, p: p, c: "#000000" });
    });
    lastPts = hoverPoints();
    boxEdges().concat(shelfEdges()).forEach(function (e) {
      var p = project(e[0][0], e[0][1], e[0][2]), q = project(e[1][0], e[1][1], e[1][2]);
      if (p && q) prims.push({ d: 0.5 * (p[2] + q[2]) + 2e-6, kind: 3, p: p, q: q, c: e[2] });
    });
    prims.sort(function (a, b) { return b.d - a.d; });
    var s = focal / cam.dist;  // pixels per metre near the centre of the scene
    ctx.lineCap = "round";
    prims.forEach(function (e) {
      if (e.kind === 1) {
        ctx.strokeStyle = e.c; ctx.lineWidth = Math.max(1.5, Math.min(5, 0.012 * s)); line(e.p, e.q);
      } else if (e.kind === 3) {
        ctx.strokeStyle = e.c; ctx.lineWidth = 1.5; line(e.p, e.q);
      } else if (e.kind === 0) {
        ctx.fillStyle = e.c; ctx.beginPath();
        ctx.arc(e.p[0], e.p[1], Math.max(2, Math.min(6, 0.018 * s)), 0, 2 * Math.PI); ctx.fill();
      } else {
        var r = Math.max(5, Math.min(10, 0.03 * s));
        ctx.strokeStyle = e.c; ctx.lineWidth = 2; ctx.beginPath();
        ctx.arc(e.p[0], e.p[1], r, 0, 2 * Math.PI); ctx.stroke();
        line([e.p[0] - r * 1.4, e.p[1]], [e.p[0] + r * 1.4, e.p[1]]);
        line([e.p[0], e.p[1] - r * 1.4], [e.p[0], e.p[1] + r * 1.4]);
      }
    });
    updateReadouts();
    drawCurve();
  }

  // ------------------------------------------- box, shelves, hover, curve
  var lastPts = [];
  function hoverPoints() {
    var out = [];
    motions.forEach(function (m, i) {
      var X = m.cur, o = m.off, names = DATA.motions[i].markers;
      for (var j = 0; j < m.nm; j++) {
        var p = project(X[3 * j] + o[0], X[3 * j + 1] + o[1], X[3 * j + 2] + o[2]);
        if (p) out.push([p[0], p[1], names[j]]);
      }
    });
    return out;
  }
  function boxEdges() {
    var B = DATA.box;
    if (!B || !motions.length) return [];
    var m = motions[0];
    if (!B.frames[m.frame]) return [];
    var X = m.cur, o = m.off, a = B.a * 3, b = B.b * 3;
    var pa = [X[a] + o[0], X[a + 1] + o[1], X[a + 2] + o[2]];
    var pb = [X[b] + o[0], X[b + 1] + o[1], X[b + 2] + o[2]];
    if (!(isFinite(pa[0]) && isFinite(pb[0]))) return [];
    var w = [pb[0] - pa[0], pb[1] - pa[1], 0];                 // grip to grip, horizontal
    var wn = Math.hypot(w[0], w[1]) || 1;
    var d = [-w[1] / wn * B.depth / 2, w[0] / wn * B.depth / 2, 0];  // horizontal, normal
    var h = B.height / 2, c = [(pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2, (pa[2] + pb[2]) / 2];
    var hw = [(pb[0] - pa[0]) / 2, (pb[1] - pa[1]) / 2, 0];
    var v = [];
    [-1, 1].forEach(function (sx) { [-1, 1].forEach(function (sy) { [-1, 1].forEach(function (sz) {
      v.push([c[0] + sx * hw[0] + sy * d[0], c[1] + sx * hw[1] + sy * d[1], c[2] + sz * h]);
    }); }); });
    var pairs = [[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]];
    return pairs.map(function (p) { return [v[p[0]], v[p[1]], "#8a5a2b"]; });
  }
  function shelfEdges() {
    var out = [];
    (DATA.shelves || []).forEach(function (s) {
      var z = s[2] - 0.1, x0 = s[0] - 0.3, x1 = s[0] + 0.3, y0 = s[1] - 0.05, y1 = s[1] + 0.3;
      var c = [[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]];
      for (var i = 0; i < 4; i++) out.push([c[i], c[(i + 1) % 4], "#555555"]);
    });
    return out;
  }
  var tip = document.getElementById("tip");
  function showHover(x, y) {
    var best = null, bd = 100;  // within 10 px
    lastPts.forEach(function (p) {
      var dd = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
      if (dd < bd) { bd = dd; best = p; }
    });
    if (best) {
      tip.textContent = best[2]; tip.style.left = (best[0] + 10) + "px";
      tip.style.top = (best[1] - 24) + "px"; tip.style.display = "block";
      body.setAttribute("data-hover", best[2]);
    } else {
      tip.style.display = "none"; body.setAttribute("data-hover", "");
    }
  }
  var curveCanvas = document.getElementById("curve");
  var C = DATA.curve;
  if (!C) curveCanvas.style.display = "none";
  function curveAt(t) {
    var T = C.times, V = C.values, k = frameAt(T, t), k1 = Math.min(k + 1, T.length - 1);
    if (V[k] === null || V[k1] === null) return NaN;
    if (k1 === k || t <= T[k]) return V[k];
    var a = Math.min(1, (t - T[k]) / (T[k1] - T[k]));
    return V[k] * (1 - a) + V[k1] * a;
  }
  function drawCurve() {
    if (!C) return;
    var dpr = window.devicePixelRatio || 1, cw = 380, chh = 130;
    if (curveCanvas.width !== cw * dpr) { curveCanvas.width = cw * dpr; curveCanvas.height = chh * dpr; }
    var g = curveCanvas.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "rgba(255,255,255,0.92)"; g.fillRect(0, 0, cw, chh);
    g.strokeStyle = "#ccc"; g.strokeRect(0.5, 0.5, cw - 1, chh - 1);
    var vals = C.values.filter(function (v) { return v !== null; });
    var vmin = Math.min.apply(null, vals), vmax = Math.max.apply(null, vals);
    if (!(vmax > vmin)) { vmax = vmin + 1; }
    var L = 44, R = 8, T0 = 18, B0 = 20, t0 = C.times[0], t1 = C.times[C.times.length - 1];
    function sx(t) { return L + (cw - L - R) * (t - t0) / (t1 - t0); }
    function sy(v) { return chh - B0 - (chh - B0 - T0) * (v - vmin) / (vmax - vmin); }
    g.fillStyle = "#333"; g.font = "11px system-ui, sans-serif";
    g.fillText(C.label, L, 12);
    g.fillText(vmax.toPrecision(4), 2, T0 + 4); g.fillText(vmin.toPrecision(4), 2, chh - B0);
    g.fillText(t0.toFixed(2) + " s", L, chh - 5); g.fillText(t1.toFixed(2) + " s", cw - R - 40, chh - 5);
    g.strokeStyle = "#1f77b4"; g.lineWidth = 1.5; g.beginPath();
    var pen = false;
    for (var i = 0; i < C.times.length; i++) {
      var v = C.values[i];
      if (v === null) { pen = false; continue; }
      if (pen) g.lineTo(sx(C.times[i]), sy(v)); else g.moveTo(sx(C.times[i]), sy(v));
      pen = true;
    }
    g.stroke();
    var tc = Math.min(t1, Math.max(t0, state.t)), vc = curveAt(tc);
    g.strokeStyle = "#d62728"; g.lineWidth = 1; g.beginPath();
    g.moveTo(sx(tc), T0); g.lineTo(sx(tc), chh - B0); g.stroke();
    if (isFinite(vc)) {
      g.fillStyle = "#d62728"; g.beginPath(); g.arc(sx(tc), sy(vc), 3, 0, 2 * Math.PI); g.fill();
      g.fillText(vc.toPrecision(4), Math.min(sx(tc) + 4, cw - 50), T0 + 12);
    }
    body.setAttribute("data-curve-value", isFinite(vc) ? vc.toFixed(6) : "");
    body.setAttribute("data-curve-x", sx(tc).toFixed(2));
  }

  // -------------------------------------------------------------- readouts
  var clock = document.getElementById("clock");
  var playBtn = document.getElementById("play");
  var legend = document.getElementById("legend");
  var frameSpans = [];
  document.getElementById("title").textContent = DATA.title;
  motions.forEach(function (m) {
    var row = document.createElement("div"); row.className = "row";
    var sw = document.createElement("span"); sw.className = "swatch"; sw.style.background = m.color;
    var lab = document.createElement("span"); lab.textContent = m.label;
    var fr = document.createElement("span"); fr.className = "frame";
    row.appendChild(sw); row.appendChild(lab); row.appendChild(fr);
    legend.appendChild(row);
    frameSpans.push(fr);
  });
  if (targets.length) {
    var row = document.createElement("div"); row.className = "row";
    var sw = document.createElement("span"); sw.className = "target";
    var lab = document.createElement("span");
    lab.textContent = targets.length === 1 ? "target" : "targets (" + targets.length + ")";
    row.appendChild(sw); row.appendChild(lab); legend.appendChild(row);
  }

  function updateReadouts() {
    clock.textContent = "t = " + state.t.toFixed(3) + " s / " + tmax.toFixed(3) + " s";
    motions.forEach(function (m, i) {
      frameSpans[i].textContent = "frame " + (m.frame + 1) + "/" + m.nf;
    });
    scrub.value = String(Math.round((state.t - tmin) / dt));
    playBtn.textContent = state.playing ? "Pause" : "Play";
    body.setAttribute("data-t", state.t.toFixed(6));
    body.setAttribute("data-playing", state.playing ? "1" : "0");
    body.setAttribute("data-frames", motions.map(function (m) { return m.frame; }).join(","));
  }

  // ------------------------------------------------------------- animation
  var pending = false;
  function requestDraw() {
    if (pending) return;
    pending = true;
    window.requestAnimationFrame(function () { pending = false; draw(); });
  }
  function tick(now) {
    if (state.playing) {
      if (state.last !== null) {
        state.t += state.speed * (now - state.last) / 1000;
        if (state.t > tmax) {
          if (state.loop && tmax > tmin) state.t = tmin + (state.t - tmax) % (tmax - tmin);
          else { state.t = tmax; state.playing = false; }
        }
      }
      state.last = now;
      draw();
    } else {
      state.last = null;
    }
    window.requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    state.playing = on; state.last = null;
    if (on && state.t >= tmax && tmax > tmin) state.t = tmin;
    playBtn.textContent = on ? "Pause" : "Play";
    body.setAttribute("data-playing", on ? "1" : "0");
    requestDraw();
  }
  function setTime(t) {
    state.t = Math.min(tmax, Math.max(tmin, t));
    requestDraw();
  }

  playBtn.addEventListener("click", function () { setPlaying(!state.playing); });
  scrub.addEventListener("input", function () {
    state.playing = false; setTime(tmin + Number(scrub.value) * dt);
  });
  document.getElementById("speed").addEventListener("change", function (e) {
    state.speed = Number(e.target.value);
  });
  document.getElementById("loop").addEventListener("change", function (e) {
    state.loop = e.target.checked;
  });
  function view(az, el) { cam.azim = az * DEG; cam.elev = el * DEG; requestDraw(); }
  document.getElementById("v-front").addEventListener("click", function () { view(90, 5); });
  document.getElementById("v-side").addEventListener("click", function () { view(0, 5); });
  document.getElementById("v-top").addEventListener("click", function () { view(-90, 89.9); });
  document.getElementById("v-reset").addEventListener("click", function () { resetView(); requestDraw(); });
  window.addEventListener("keydown", function (e) {
    if (e.target && e.target.tagName === "SELECT") return;
    if (e.key === " ") { e.preventDefault(); setPlaying(!state.playing); }
    else if (e.key === "ArrowRight") { state.playing = false; setTime(state.t + dt); }
    else if (e.key === "ArrowLeft") { state.playing = false; setTime(state.t - dt); }
  });

  // Mouse / touch: drag to orbit, shift-drag (or right drag) to pan, wheel to zoom.
  var drag = null;
  canvas.addEventListener("pointerdown", function (e) {
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
    canvas.classList.add("dragging");
    if (canvas.setPointerCapture) canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", function (e) {
    if (!drag) { showHover(e.clientX, e.clientY); return; }
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      var k = cam.dist / focal, r = basis[0], u = basis[1];
      for (var i = 0; i < 3; i++) cam.target[i] += k * (-dx * r[i] + dy * u[i]);
    } else {
      cam.azim -= dx * 0.01;
      cam.elev = Math.max(-89.9 * DEG, Math.min(89.9 * DEG, cam.elev + dy * 0.01));
    }
    requestDraw();
  });
  function endDrag() { drag = null; canvas.classList.remove("dragging"); }
  canvas.addEventListener("pointerup", endDrag);
  canvas.addEventListener("pointercancel", endDrag);
  canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    cam.dist *= Math.exp(0.001 * e.deltaY);
    cam.dist = Math.max(0.05 * radius, Math.min(50 * radius, cam.dist));
    requestDraw();
  }, { passive: false });
  window.addEventListener("resize", requestDraw);

  // Start options from the URL fragment: #t=0.5&paused&azim=30&elev=10
  var opts = {};
  (window.location.hash || "").replace(/^#/, "").split("&").forEach(function (kv) {
    if (!kv) return;
    var i = kv.indexOf("=");
    if (i < 0) opts[decodeURIComponent(kv)] = "";
    else opts[decodeURIComponent(kv.slice(0, i))] = decodeURIComponent(kv.slice(i + 1));
  });
  if ("t" in opts && isFinite(Number(opts.t))) state.t = Math.min(tmax, Math.max(tmin, Number(opts.t)));
  if ("paused" in opts) state.playing = false;
  if ("azim" in opts && isFinite(Number(opts.azim))) cam.azim = Number(opts.azim) * DEG;
  if ("elev" in opts && isFinite(Number(opts.elev))) cam.elev = Number(opts.elev) * DEG;

  // Draw the first frame synchronously so that a headless load sees a finished picture.
  draw();
  body.setAttribute("data-status", "ok");
  if ("hover" in opts) {  // #hover=NAME: show that marker's label (for tests, screenshots)
    lastPts.forEach(function (p) { if (p[2] === opts.hover) showHover(p[0], p[1]); });
  }
  window.motionregViewer = { setTime: setTime, play: function () { setPlaying(true); },
    pause: function () { setPlaying(false); }, state: state, camera: cam, project: project,
    hover: showHover };
  window.requestAnimationFrame(tick);
})();
