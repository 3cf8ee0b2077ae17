// flatfloor report: the animated replay of a run (or several, overlaid) on the floor map.
// Data: the JSON in #flatfloor-data (see flatfloor.analysis.report._replay_data).
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("flatfloor-data").textContent);
  var runs = data.runs;
  var COLORS = ["#1f6feb", "#d1495b", "#2a9d8f", "#8e5ad7"];
  var canvas = document.getElementById("replay");
  var ctx = canvas.getContext("2d");
  var playBtn = document.getElementById("play");
  var scrub = document.getElementById("scrub");
  var timeLabel = document.getElementById("time");
  var speedSel = document.getElementById("speed");
  var viewSel = document.getElementById("view");
  var trailBox = document.getElementById("trail");
  var readout = document.getElementById("readout");

  function last(a) { return a[a.length - 1]; }
  var tStart = Math.min.apply(null, runs.map(function (r) { return r.t[0]; }));
  var tEnd = Math.max.apply(null, runs.map(function (r) { return last(r.t); }));
  var t = tStart, playing = false, lastWall = null;
  var W = 720, H = 620, view = null;

  var floorImg = null;
  if (data.floor) {
    floorImg = new Image();
    floorImg.onload = function () { draw(); };
    floorImg.src = data.floor.image;
  }

  // ------------------------------------------------------------------ view
  function finite(v) { return v !== null && isFinite(v); }
  function computeView() {
    var x0, x1, y0, y1, margin;
    if (viewSel.value === "floor") {
      x0 = -data.area[0] / 2; x1 = data.area[0] / 2; y0 = -data.area[1] / 2; y1 = data.area[1] / 2;
      margin = 0.15;
    } else {
      x0 = Infinity; x1 = -Infinity; y0 = Infinity; y1 = -Infinity;
      runs.forEach(function (r) {
        [[r.x, r.y], [r.rx, r.ry]].forEach(function (p) {
          for (var i = 0; i < p[0].length; i++) {
            if (finite(p[0][i]) && finite(p[1][i])) {
              x0 = Math.min(x0, p[0][i]); x1 = Math.max(x1, p[0][i]);
              y0 = Math.min(y0, p[1][i]); y1 = Math.max(y1, p[1][i]);
            }
          }
        });
      });
      if (!isFinite(x0)) { x0 = -1; x1 = 1; y0 = -1; y1 = 1; }
      margin = runs[0].radius + 0.35;
    }
    x0 -= margin; x1 += margin; y0 -= margin; y1 += margin;
    var s = Math.min(W / (x1 - x0), H / (y1 - y0));
    view = { s: s, cx: (x0 + x1) / 2, cy: (y0 + y1) / 2 };
  }
  function X(x) { return W / 2 + (x - view.cx) * view.s; }
  function Y(y) { return H / 2 - (y - view.cy) * view.s; }

  function resize() {
    var dpr = window.devicePixelRatio || 1;
    var cssW = canvas.clientWidth || 720;
    W = cssW; H = Math.round(cssW * 620 / 720);
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
    canvas.style.height = H + "px";
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    computeView();
    draw();
  }

  // ------------------------------------------------------------------ drawing
  function index(r, time) {
    var lo = 0, hi = r.t.length - 1;
    if (time <= r.t[0]) return 0;
    if (time >= r.t[hi]) return hi;
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (r.t[mid] <= time) lo = mid; else hi = mid;
    }
    return lo;
  }

  function polyline(xs, ys, upto) {
    ctx.beginPath();
    var pen = false;
    for (var i = 0; i <= upto; i++) {
      if (!finite(xs[i]) || !finite(ys[i])) { pen = false; continue; }
      if (pen) ctx.lineTo(X(xs[i]), Y(ys[i])); else { ctx.moveTo(X(xs[i]), Y(ys[i])); pen = true; }
    }
    ctx.stroke();
  }

  function drawFloor() {
    ctx.fillStyle = "#cfd4da";
    ctx.fillRect(0, 0, W, H);
    var ax = data.area[0] / 2, ay = data.area[1] / 2;
    if (floorImg && floorImg.complete && data.floor) {
      var e = data.floor.extent;
      ctx.imageSmoothingEnabled = true;
      ctx.drawImage(floorImg, X(e[0]), Y(e[3]), (e[1] - e[0]) * view.s, (e[3] - e[2]) * view.s);
    } else {
      ctx.fillStyle = "#eef0f2";
      ctx.fillRect(X(-ax), Y(ay), 2 * ax * view.s, 2 * ay * view.s);
    }
    // grid every 0.5 m (labels every metre)
    var step = view.s > 120 ? 0.25 : 0.5;
    ctx.lineWidth = 1;
    ctx.font = "11px system-ui, sans-serif";
    var gx0 = Math.floor((view.cx - W / 2 / view.s) / step) * step;
    var gy0 = Math.floor((view.cy - H / 2 / view.s) / step) * step;
    for (var gx = gx0; X(gx) <= W; gx += step) {
      var major = Math.abs(gx - Math.round(gx)) < 1e-6;
      ctx.strokeStyle = major ? "rgba(255,255,255,0.55)" : "rgba(255,255,255,0.25)";
      ctx.beginPath(); ctx.moveTo(Math.round(X(gx)) + 0.5, 0); ctx.lineTo(Math.round(X(gx)) + 0.5, H); ctx.stroke();
      if (major) { ctx.fillStyle = "rgba(20,30,45,0.65)"; ctx.fillText(gx.toFixed(0) + " m", X(gx) + 3, H - 6); }
    }
    for (var gy = gy0; Y(gy) >= 0; gy += step) {
      var majorY = Math.abs(gy - Math.round(gy)) < 1e-6;
      ctx.strokeStyle = majorY ? "rgba(255,255,255,0.55)" : "rgba(255,255,255,0.25)";
      ctx.beginPath(); ctx.moveTo(0, Math.round(Y(gy)) + 0.5); ctx.lineTo(W, Math.round(Y(gy)) + 0.5); ctx.stroke();
      if (majorY) { ctx.fillStyle = "rgba(20,30,45,0.65)"; ctx.fillText(gy.toFixed(0) + " m", 4, Y(gy) - 3); }
    }
    // the floor's edge
    ctx.strokeStyle = "rgba(20,30,45,0.55)"; ctx.lineWidth = 1.5; ctx.setLineDash([6, 4]);
    ctx.strokeRect(X(-ax), Y(ay), 2 * ax * view.s, 2 * ay * view.s);
    ctx.setLineDash([]);
  }

  function drawFlame(px, py, dx, dy, th, len) {
    // exhaust leaves opposite to the force direction; body → world rotation by th
    var c = Math.cos(th), s = Math.sin(th);
    var bx = -dx, by = -dy;
    var ux = c * bx - s * by, uy = s * bx + c * by;      // plume direction, world
    var vx = -uy, vy = ux;                               // across the plume
    var w = len * 0.32;
    var tipX = px + ux * len, tipY = py + uy * len;
    var g = ctx.createLinearGradient(X(px), Y(py), X(tipX), Y(tipY));
    g.addColorStop(0, "rgba(255,246,200,0.98)");
    g.addColorStop(0.35, "rgba(255,170,40,0.95)");
    g.addColorStop(1, "rgba(230,60,20,0)");
    ctx.fillStyle = g;
    ctx.beginPath();
    ctx.moveTo(X(px + vx * w * 0.5), Y(py + vy * w * 0.5));
    ctx.quadraticCurveTo(X(px + ux * len * 0.45 + vx * w), Y(py + uy * len * 0.45 + vy * w), X(tipX), Y(tipY));
    ctx.quadraticCurveTo(X(px + ux * len * 0.45 - vx * w), Y(py + uy * len * 0.45 - vy * w),
      X(px - vx * w * 0.5), Y(py - vy * w * 0.5));
    ctx.closePath();
    ctx.fill();
  }

  function drawPlatform(r, i, color) {
    var x = r.x[i], y = r.y[i], th = r.th[i];
    if (!finite(x) || !finite(y) || !finite(th)) return;
    var R = r.radius, c = Math.cos(th), s = Math.sin(th);
    function wx(bx, by) { return x + c * bx - s * by; }
    function wy(bx, by) { return y + s * bx + c * by; }
    ctx.fillStyle = "rgba(255,255,255,0.5)";
    ctx.beginPath(); ctx.arc(X(x), Y(y), R * view.s, 0, 2 * Math.PI); ctx.fill();
    // thruster flames over the body's fill, under its outline
    var bits = r.on[i] || 0;
    for (var k = 0; k < r.thrusters.length; k++) {
      if (bits & (1 << k)) {
        var p = r.thrusters[k];
        drawFlame(wx(p[0], p[1]), wy(p[0], p[1]), p[2], p[3], th, Math.max(0.18, R * 0.7));
      }
    }
  }

  function drawPlatformTop(r, i, color) {
    var x = r.x[i], y = r.y[i], th = r.th[i];
    if (!finite(x) || !finite(y) || !finite(th)) return;
    var R = r.radius, c = Math.cos(th), s = Math.sin(th);
    function wx(bx, by) { return x + c * bx - s * by; }
    function wy(bx, by) { return y + s * bx + c * by; }
    ctx.strokeStyle = color; ctx.lineWidth = 2.2;
    ctx.beginPath(); ctx.arc(X(x), Y(y), R * view.s, 0, 2 * Math.PI); ctx.stroke();
    // reaction wheel: an arc whose sweep is the speed over the limit
    var wheel = r.wheel[i];
    if (finite(wheel) && r.wheel_limit > 0) {
      var frac = Math.max(-1, Math.min(1, wheel / r.wheel_limit));
      ctx.strokeStyle = Math.abs(frac) > 0.97 ? "#d62828" : "rgba(60,70,85,0.55)";
      ctx.lineWidth = 3;
      ctx.beginPath();
      var a0 = -th - Math.PI / 2;
      ctx.arc(X(x), Y(y), R * 0.42 * view.s, a0, a0 - frac * 1.5 * Math.PI, frac > 0);
      ctx.stroke();
    }
    // thruster blocks
    ctx.fillStyle = "#39424e";
    for (var j = 0; j < r.thrusters.length; j++) {
      var q = r.thrusters[j];
      ctx.beginPath(); ctx.arc(X(wx(q[0], q[1])), Y(wy(q[0], q[1])), Math.max(2, 0.025 * view.s), 0, 2 * Math.PI); ctx.fill();
    }
    // heading arrow
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = 2.5;
    ctx.beginPath(); ctx.moveTo(X(x), Y(y)); ctx.lineTo(X(wx(R * 0.8, 0)), Y(wy(R * 0.8, 0))); ctx.stroke();
    ctx.beginPath();
    ctx.moveTo(X(wx(R * 1.0, 0)), Y(wy(R * 1.0, 0)));
    ctx.lineTo(X(wx(R * 0.72, R * 0.13)), Y(wy(R * 0.72, R * 0.13)));
    ctx.lineTo(X(wx(R * 0.72, -R * 0.13)), Y(wy(R * 0.72, -R * 0.13)));
    ctx.closePath(); ctx.fill();
    ctx.beginPath(); ctx.arc(X(x), Y(y), 3, 0, 2 * Math.PI); ctx.fill();
  }

  function drawGhost(r, i, color) {
    var x = r.rx[i], y = r.ry[i], th = r.rth[i];
    if (!finite(x) || !finite(y)) return;
    ctx.strokeStyle = "#1d2530"; ctx.globalAlpha = 0.6; ctx.lineWidth = 1.3; ctx.setLineDash([5, 4]);
    ctx.beginPath(); ctx.arc(X(x), Y(y), r.radius * view.s, 0, 2 * Math.PI); ctx.stroke();
    ctx.setLineDash([]);
    if (finite(th)) {
      ctx.beginPath(); ctx.moveTo(X(x), Y(y));
      ctx.lineTo(X(x + Math.cos(th) * r.radius), Y(y + Math.sin(th) * r.radius)); ctx.stroke();
    }
    ctx.globalAlpha = 1;
  }

  function scaleBar() {
    var len = view.s >= 150 ? 0.5 : 1.0;
    var x0 = W - 20 - len * view.s, y0 = H - 22;
    ctx.fillStyle = "rgba(255,255,255,0.8)";
    ctx.fillRect(x0 - 8, y0 - 18, len * view.s + 16, 28);
    ctx.strokeStyle = "#1d2530"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x0 + len * view.s, y0); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(x0, y0 - 4); ctx.lineTo(x0, y0 + 4);
    ctx.moveTo(x0 + len * view.s, y0 - 4); ctx.lineTo(x0 + len * view.s, y0 + 4); ctx.stroke();
    ctx.fillStyle = "#1d2530"; ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "center";
    ctx.fillText(len + " m", x0 + len * view.s / 2, y0 - 6); ctx.textAlign = "left";
  }

  function draw() {
    if (!view) computeView();
    drawFloor();
    var parts = [];
    runs.forEach(function (r, k) {
      drawPlatform(r, index(r, t), COLORS[k % COLORS.length]);
    });
    runs.forEach(function (r, k) {
      var color = COLORS[k % COLORS.length];
      var i = index(r, t);
      ctx.strokeStyle = color; ctx.globalAlpha = 0.7; ctx.lineWidth = 1.4; ctx.setLineDash([6, 5]);
      polyline(r.rx, r.ry, r.rx.length - 1);
      ctx.setLineDash([]); ctx.globalAlpha = 1;
      if (trailBox.checked) {
        ctx.strokeStyle = color; ctx.lineWidth = 2; polyline(r.x, r.y, i);
      }
      drawGhost(r, i, color);
      drawPlatformTop(r, i, color);
      var exy = (finite(r.rx[i]) && finite(r.x[i])) ?
        Math.hypot(r.x[i] - r.rx[i], r.y[i] - r.ry[i]) * 100 : null;
      var n = 0, bits = r.on[i] || 0;
      while (bits) { n += bits & 1; bits >>= 1; }
      parts.push((runs.length > 1 ? r.label.replace(/[<>&]/g, "") + ": " : "") +
        "e_xy " + (exy === null ? "–" : exy.toFixed(1) + " cm") +
        " · wheel " + (finite(r.wheel[i]) ? r.wheel[i].toFixed(1) + " rad/s" : "–") +
        " · " + n + " firing");
    });
    scaleBar();
    timeLabel.textContent = "t = " + t.toFixed(1) + " s / " + tEnd.toFixed(1) + " s";
    readout.innerHTML = parts.map(function (p, k) {
      return '<span style="color:' + COLORS[k % COLORS.length] + '">●</span> ' + p;
    }).join("<br>");
    if (!scrub.matches(":active")) {
      scrub.value = String(Math.round(1000 * (t - tStart) / Math.max(1e-9, tEnd - tStart)));
    }
  }

  // ------------------------------------------------------------------ playback
  function frame(now) {
    if (!playing) return;
    if (lastWall !== null) {
      t += (now - lastWall) / 1000 * parseFloat(speedSel.value);
    }
    lastWall = now;
    if (t >= tEnd) { t = tEnd; setPlaying(false); }
    draw();
    if (playing) window.requestAnimationFrame(frame);
  }
  function setPlaying(on) {
    playing = on;
    playBtn.textContent = on ? "❚❚ Pause" : "▶ Play";
    lastWall = null;
    if (on) {
      if (t >= tEnd) t = tStart;
      window.requestAnimationFrame(frame);
    }
  }
  playBtn.addEventListener("click", function () { setPlaying(!playing); });
  scrub.addEventListener("input", function () {
    t = tStart + (tEnd - tStart) * parseInt(scrub.value, 10) / 1000;
    draw();
  });
  viewSel.addEventListener("change", function () { computeView(); draw(); });
  trailBox.addEventListener("change", draw);
  document.addEventListener("keydown", function (e) {
    if (e.code === "Space" && e.target === document.body) { e.preventDefault(); setPlaying(!playing); }
  });
  window.addEventListener("resize", resize);

  // legend
  var legend = document.getElementById("legend");
  var items = [];
  runs.forEach(function (r, k) {
    var c = COLORS[k % COLORS.length];
    var name = runs.length > 1 ? r.label + ": " : "";
    items.push('<span><i style="border-color:' + c + '"></i>' + name + "actual</span>");
    items.push('<span><i class="dash" style="border-color:' + c + '"></i>' + name + "reference</span>");
  });
  items.push('<span><i class="flame"></i>thruster firing</span>');
  items.push('<span>inner arc: wheel speed / limit</span>');
  legend.innerHTML = items.join("");

  // for scripts and tests: the replay's state, and a seek
  window.flatfloorReplay = {
    time: function () { return t; },
    playing: function () { return playing; },
    seek: function (time) { t = Math.max(tStart, Math.min(tEnd, time)); draw(); },
    end: tEnd
  };
  resize();
})();
