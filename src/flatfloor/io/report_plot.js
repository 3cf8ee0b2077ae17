// flatfloor report: the run's plots, drawn on canvases in the browser from the samples in
// #flatfloor-data (flatfloor.io.report.plot_data). A small plotting library of its own:
// panels stacked on one time axis; lines, steps, points, limit lines, shaded spans and rows
// of open spans (the valves). Drag across a plot to zoom in on a span of time (on the ground
// track: a box), scroll to zoom at the cursor, double-click to see the whole run again; the
// time plots zoom together. The values under the cursor show beside it.
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("flatfloor-data").textContent);
  var runs = data.plots || [];
  var replays = data.runs || [];
  var COLORS = ["#1f6feb", "#d1495b", "#2a9d8f", "#8e5ad7"];
  var REF = "#1d2530", EST = "#e8871e", RAW = "#8a939e", LIMIT = "#d62828";
  var M = { left: 64, right: 14, top: 10, bottom: 34, gap: 12 };
  var PANEL_H = 150, FONT = "11px system-ui, sans-serif";
  var single = runs.length === 1;

  function finite(v) { return v !== null && v !== undefined && isFinite(v); }

  // ------------------------------------------------------------------ ticks and numbers
  function niceStep(span, n) {
    var raw = span / Math.max(1, n), p = Math.pow(10, Math.floor(Math.log10(raw)));
    var f = raw / p;
    return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * p;
  }
  function ticks(lo, hi, n) {
    var step = niceStep(hi - lo, n), out = [];
    for (var v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return { values: out, step: step };
  }
  function label(v, step) {
    var d = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    return v.toFixed(Math.min(d, 6));
  }
  function fmtValue(v) {
    if (!finite(v)) return "–";
    var a = Math.abs(v);
    return a !== 0 && (a < 1e-3 || a >= 1e5) ? v.toExponential(3) : v.toPrecision(4);
  }
  function lowerBound(a, x) {  // first index with a[i] >= x (a sorted)
    var lo = 0, hi = a.length;
    while (lo < hi) { var mid = (lo + hi) >> 1; if (a[mid] < x) lo = mid + 1; else hi = mid; }
    return lo;
  }

  // ------------------------------------------------------------------ the plot
  // spec: {name, equal (an x-y plot), xlabel, panels: [{ylabel, lines: [{x, y, color, width,
  // dash, kind: line|step|points, label}], hlines: [{y, color, dash}], bands: [[x0, x1]],
  // rows: [{label, spans: [[a, b]], color}], ylim: [lo, hi], ymin: number}], legend: [...]}
  function Plot(fig, spec) {
    this.fig = fig; this.spec = spec; this.name = spec.name;
    this.equal = !!spec.equal;
    var legend = document.createElement("div");
    legend.className = "plotlegend";
    legend.innerHTML = (spec.legend || []).map(function (e) {
      return '<span><i class="' + (e.style || "") + '" style="border-color:' + e.color +
        (e.style === "box" ? ";background:" + e.color : "") + '"></i>' +
        e.label.replace(/[<>&]/g, "") + "</span>";
    }).join("");
    this.canvas = document.createElement("canvas");
    this.tip = document.createElement("div"); this.tip.className = "plotvalue";
    var bar = document.createElement("div"); bar.className = "plotbar";
    var reset = document.createElement("button"); reset.type = "button"; reset.textContent = "reset";
    bar.appendChild(reset);
    var cap = fig.querySelector("figcaption");
    fig.insertBefore(legend, cap); fig.insertBefore(this.canvas, cap);
    fig.appendChild(this.tip); fig.appendChild(bar);
    this.ctx = this.canvas.getContext("2d");
    this.base = document.createElement("canvas");
    this.full = this.extent();
    this.x0 = this.full[0]; this.x1 = this.full[1];
    this.y0 = this.full[2]; this.y1 = this.full[3];
    this.drawnPoints = 0;
    this.drag = null; this.hover = null;
    var self = this;
    reset.addEventListener("click", function () { self.reset(); });
    this.listen();
  }

  Plot.prototype.extent = function () {
    var x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    this.spec.panels.forEach(function (p) {
      (p.lines || []).forEach(function (l) {
        for (var i = 0; i < l.x.length; i++) {
          if (finite(l.x[i]) && finite(l.y[i])) {
            if (l.x[i] < x0) x0 = l.x[i]; if (l.x[i] > x1) x1 = l.x[i];
            if (l.y[i] < y0) y0 = l.y[i]; if (l.y[i] > y1) y1 = l.y[i];
          }
        }
      });
      (p.rows || []).forEach(function (r) {
        r.spans.forEach(function (s) { x0 = Math.min(x0, s[0]); x1 = Math.max(x1, s[1]); });
      });
    });
    if (this.spec.xrange) { x0 = this.spec.xrange[0]; x1 = this.spec.xrange[1]; }
    if (!isFinite(x0)) { x0 = 0; x1 = 1; }
    if (x1 <= x0) { x1 = x0 + 1; }
    if (!isFinite(y0)) { y0 = -1; y1 = 1; }
    if (this.equal) {
      var m = 0.05 * Math.max(x1 - x0, y1 - y0, 0.2);
      return [x0 - m, x1 + m, y0 - m, y1 + m];
    }
    return [x0, x1, y0, y1];
  };

  Plot.prototype.layout = function () {
    var n = this.spec.panels.length;
    var w = this.canvas.clientWidth || 560;
    var ph = this.equal ? Math.min(520, w - M.left - M.right) : (this.spec.panelHeight || PANEL_H);
    var h = M.top + n * ph + (n - 1) * M.gap + M.bottom;
    var dpr = window.devicePixelRatio || 1;
    if (this.W !== w || this.H !== h || this.dpr !== dpr) {
      this.W = w; this.H = h; this.dpr = dpr;
      [this.canvas, this.base].forEach(function (c) {
        c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
      });
      this.canvas.style.height = h + "px";
    }
    this.boxes = [];
    for (var k = 0; k < n; k++) {
      this.boxes.push({ l: M.left, r: w - M.right, t: M.top + k * (ph + M.gap),
        b: M.top + k * (ph + M.gap) + ph });
    }
  };

  // the y range of a panel over the visible time span (or the zoomed box of an x-y plot)
  Plot.prototype.yrange = function (p) {
    if (this.equal) return [this.y0, this.y1];
    if (p.ylim) return p.ylim;
    var lo = Infinity, hi = -Infinity, x0 = this.x0, x1 = this.x1;
    (p.lines || []).forEach(function (l) {
      var i = Math.max(0, lowerBound(l.x, x0) - 1), n = l.x.length;
      for (; i < n; i++) {
        var v = l.y[i];
        if (finite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
        if (l.x[i] > x1) break;
      }
    });
    (p.hlines || []).forEach(function (h) {
      if (h.always) { lo = Math.min(lo, h.y); hi = Math.max(hi, h.y); }
    });
    if (p.rows) return [-0.6, p.rows.length - 0.4];
    if (!isFinite(lo)) { lo = -1; hi = 1; }
    if (p.ymin !== undefined) lo = Math.min(p.ymin, lo);
    var span = hi - lo, pad = span > 0 ? 0.06 * span : Math.max(1e-3, Math.abs(hi) * 0.1, 1e-6);
    lo = p.ymin !== undefined && lo >= p.ymin ? p.ymin : lo - pad;
    return [lo, hi + pad];
  };

  Plot.prototype.draw = function () {
    this.layout();
    var ctx = this.base.getContext("2d"), self = this;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.clearRect(0, 0, this.W, this.H);
    ctx.font = FONT;
    this.drawnPoints = 0;
    if (this.equal) this.fitEqual();
    this.ranges = [];
    this.spec.panels.forEach(function (p, k) {
      var box = self.boxes[k], yr = self.yrange(p);
      self.ranges.push(yr);
      self.drawPanel(ctx, p, box, yr, k === self.spec.panels.length - 1);
    });
    this.blit();
  };

  // an x-y plot: the same metres per pixel on both axes, the box widened to fit
  Plot.prototype.fitEqual = function () {
    var b = this.boxes[0], w = b.r - b.l, h = b.b - b.t;
    var sx = (this.x1 - this.x0) / w, sy = (this.y1 - this.y0) / h, s = Math.max(sx, sy);
    var cx = (this.x0 + this.x1) / 2, cy = (this.y0 + this.y1) / 2;
    this.x0 = cx - s * w / 2; this.x1 = cx + s * w / 2;
    this.y0 = cy - s * h / 2; this.y1 = cy + s * h / 2;
  };

  Plot.prototype.drawPanel = function (ctx, p, box, yr, last) {
    var x0 = this.x0, x1 = this.x1, y0 = yr[0], y1 = yr[1];
    function X(x) { return box.l + (x - x0) / (x1 - x0) * (box.r - box.l); }
    function Y(y) { return box.b - (y - y0) / (y1 - y0) * (box.b - box.t); }
    ctx.fillStyle = "#fff"; ctx.fillRect(box.l, box.t, box.r - box.l, box.b - box.t);
    // grid and ticks
    ctx.strokeStyle = "#e6e9ed"; ctx.lineWidth = 1; ctx.fillStyle = "#66707d";
    var tx = ticks(x0, x1, Math.max(3, Math.floor((box.r - box.l) / 90)));
    ctx.textAlign = "center";
    tx.values.forEach(function (v) {
      var px = Math.round(X(v)) + 0.5;
      ctx.beginPath(); ctx.moveTo(px, box.t); ctx.lineTo(px, box.b); ctx.stroke();
      if (last) ctx.fillText(label(v, tx.step), px, box.b + 14);
    });
    ctx.textAlign = "right";
    if (p.rows) {
      p.rows.forEach(function (r, i) { ctx.fillText(r.label, box.l - 6, Y(i) + 4); });
    } else {
      var ty = ticks(y0, y1, Math.max(2, Math.floor((box.b - box.t) / 36)));
      ty.values.forEach(function (v) {
        var py = Math.round(Y(v)) + 0.5;
        ctx.beginPath(); ctx.moveTo(box.l, py); ctx.lineTo(box.r, py); ctx.stroke();
        ctx.fillText(label(v, ty.step), box.l - 6, py + 4);
      });
    }
    ctx.save();
    ctx.translate(14, (box.t + box.b) / 2); ctx.rotate(-Math.PI / 2);
    ctx.textAlign = "center"; ctx.fillStyle = "#1d2530";
    ctx.fillText(p.ylabel || "", 0, 0);
    ctx.restore();
    if (last) {
      ctx.textAlign = "center"; ctx.fillStyle = "#1d2530";
      ctx.fillText(this.spec.xlabel || "t [s]", (box.l + box.r) / 2, box.b + 29);
    }
    ctx.save();
    ctx.beginPath(); ctx.rect(box.l, box.t, box.r - box.l, box.b - box.t); ctx.clip();
    (p.bands || []).forEach(function (s) {
      ctx.fillStyle = s.color || "rgba(214,40,40,0.12)";
      ctx.fillRect(X(s[0]), box.t, X(s[1]) - X(s[0]), box.b - box.t);
    });
    var self = this;
    (p.rows || []).forEach(function (r, i) {
      ctx.fillStyle = r.color;
      var j = Math.max(0, lowerBound(r.ends, x0));
      for (; j < r.spans.length && r.spans[j][0] <= x1; j++) {
        var a = X(r.spans[j][0]), b = X(r.spans[j][1]);
        ctx.fillRect(a, Y(i + 0.4), Math.max(1, b - a), Y(i - 0.4) - Y(i + 0.4));
        self.drawnPoints++;
      }
    });
    (p.hlines || []).forEach(function (h) {
      ctx.strokeStyle = h.color || LIMIT; ctx.lineWidth = 1; ctx.setLineDash(h.dash || [2, 3]);
      ctx.beginPath(); ctx.moveTo(box.l, Y(h.y)); ctx.lineTo(box.r, Y(h.y)); ctx.stroke();
    });
    ctx.setLineDash([]);
    (p.lines || []).forEach(function (l) { self.drawLine(ctx, l, X, Y); });
    ctx.restore();
    ctx.strokeStyle = "#c4cad1"; ctx.lineWidth = 1;
    ctx.strokeRect(box.l + 0.5, box.t + 0.5, box.r - box.l - 1, box.b - box.t - 1);
  };

  Plot.prototype.drawLine = function (ctx, l, X, Y) {
    var n = l.x.length, i0 = 0, i1 = n;
    if (!this.equal) {  // only the visible span (and one sample either side)
      i0 = Math.max(0, lowerBound(l.x, this.x0) - 1);
      i1 = Math.min(n, lowerBound(l.x, this.x1) + 2);
    }
    ctx.strokeStyle = l.color; ctx.fillStyle = l.color;
    ctx.lineWidth = l.width || 1.4; ctx.setLineDash(l.dash || []);
    ctx.globalAlpha = l.alpha || 1;
    if (l.kind === "points") {
      for (var k = i0; k < i1; k++) {
        if (finite(l.x[k]) && finite(l.y[k])) {
          ctx.fillRect(X(l.x[k]) - 1, Y(l.y[k]) - 1, 2, 2); this.drawnPoints++;
        }
      }
    } else {
      ctx.beginPath();
      var pen = false, py = 0;
      for (var i = i0; i < i1; i++) {
        var xv = l.x[i], yv = l.y[i];
        if (!finite(xv) || !finite(yv)) { pen = false; continue; }
        var px = X(xv);
        if (!pen) { ctx.moveTo(px, Y(yv)); pen = true; }
        else if (l.kind === "step") { ctx.lineTo(px, py); ctx.lineTo(px, Y(yv)); }
        else ctx.lineTo(px, Y(yv));
        py = Y(yv);
        this.drawnPoints++;
      }
      ctx.stroke();
    }
    ctx.setLineDash([]); ctx.globalAlpha = 1;
  };

  // the drawing, and over it the selection or the cursor's time and values
  Plot.prototype.blit = function () {
    var ctx = this.ctx;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.clearRect(0, 0, this.canvas.width, this.canvas.height);
    ctx.drawImage(this.base, 0, 0);
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    var top = this.boxes[0].t, bottom = this.boxes[this.boxes.length - 1].b;
    if (this.drag && this.drag.moved) {
      var d = this.drag;
      ctx.fillStyle = "rgba(31,111,235,0.12)"; ctx.strokeStyle = "rgba(31,111,235,0.7)";
      var a = Math.min(d.px, d.qx), w = Math.abs(d.qx - d.px);
      var b = this.equal ? Math.min(d.py, d.qy) : top;
      var h = this.equal ? Math.abs(d.qy - d.py) : bottom - top;
      ctx.fillRect(a, b, w, h); ctx.strokeRect(a + 0.5, b + 0.5, w, h);
    } else if (this.hover && !this.equal) {
      ctx.strokeStyle = "rgba(29,37,48,0.45)"; ctx.lineWidth = 1;
      var px = Math.round(this.hover.px) + 0.5;
      ctx.beginPath(); ctx.moveTo(px, top); ctx.lineTo(px, bottom); ctx.stroke();
    }
  };

  Plot.prototype.toData = function (px, py) {
    for (var k = 0; k < this.boxes.length; k++) {
      var b = this.boxes[k];
      if (py >= b.t - M.gap / 2 && py <= b.b + M.gap / 2) {
        var x = this.x0 + (px - b.l) / (b.r - b.l) * (this.x1 - this.x0);
        var yr = this.ranges[k];
        var y = yr[1] - (py - b.t) / (b.b - b.t) * (yr[1] - yr[0]);
        return { k: k, x: x, y: y };
      }
    }
    return null;
  };

  Plot.prototype.showValues = function (px, py) {
    var at = this.toData(px, py);
    if (!at || px < M.left || px > this.W - M.right) { this.tip.style.display = "none"; return; }
    var rows = [];
    if (this.equal) {
      rows.push("x = " + fmtValue(at.x) + " m, y = " + fmtValue(at.y) + " m");
    } else {
      var p = this.spec.panels[at.k];
      rows.push("t = " + at.x.toFixed(2) + " s");
      (p.lines || []).forEach(function (l) {
        var i = Math.min(l.x.length - 1, Math.max(0, lowerBound(l.x, at.x)));
        if (i > 0 && Math.abs(l.x[i - 1] - at.x) < Math.abs(l.x[i] - at.x)) i--;
        rows.push('<span style="color:' + l.color + '">●</span> ' + l.label + ": " + fmtValue(l.y[i]));
      });
      (p.rows || []).forEach(function (r) {
        var j = lowerBound(r.ends, at.x);
        if (j < r.spans.length && r.spans[j][0] <= at.x) rows.push(r.label + ": open");
      });
    }
    this.tip.innerHTML = rows.join("<br>");
    this.tip.style.display = "block";
    var off = this.canvas.offsetTop, left = this.canvas.offsetLeft;
    var tipLeft = px + 14 + 180 > this.W ? px - 14 - this.tip.offsetWidth : px + 14;
    this.tip.style.left = (left + tipLeft) + "px";
    this.tip.style.top = (off + py + 10) + "px";
  };

  Plot.prototype.setRange = function (x0, x1, y0, y1) {
    if (!(x1 > x0)) return;
    this.x0 = x0; this.x1 = x1;
    if (this.equal && y1 > y0) { this.y0 = y0; this.y1 = y1; }
    this.draw();
  };
  Plot.prototype.zoom = function (x0, x1, y0, y1) {
    if (this.equal) { this.setRange(x0, x1, y0, y1); return; }
    var lo = Math.max(this.full[0], Math.min(x0, x1)), hi = Math.min(this.full[1], Math.max(x0, x1));
    if (hi - lo < 1e-6 * (this.full[1] - this.full[0])) return;
    linked(this).forEach(function (q) { q.setRange(lo, hi); });
  };
  Plot.prototype.reset = function () {
    if (this.equal) { this.x0 = this.full[0]; this.x1 = this.full[1]; this.y0 = this.full[2]; this.y1 = this.full[3]; this.draw(); return; }
    this.zoom(this.full[0], this.full[1]);
  };
  Plot.prototype.xrange = function () { return [this.x0, this.x1]; };

  Plot.prototype.listen = function () {
    var self = this, c = this.canvas;
    function pos(e) { var r = c.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; }
    c.addEventListener("mousedown", function (e) {
      if (e.button !== 0) return;
      var p = pos(e);
      self.drag = { px: p[0], py: p[1], qx: p[0], qy: p[1], moved: false };
      e.preventDefault();
    });
    c.addEventListener("mousemove", function (e) {
      var p = pos(e);
      if (self.drag) {
        self.drag.qx = p[0]; self.drag.qy = p[1];
        self.drag.moved = self.drag.moved || Math.abs(p[0] - self.drag.px) > 4 ||
          (self.equal && Math.abs(p[1] - self.drag.py) > 4);
      }
      self.hover = { px: p[0], py: p[1] };
      self.blit();
      self.showValues(p[0], p[1]);
    });
    c.addEventListener("mouseleave", function () {
      self.hover = null; self.tip.style.display = "none"; self.blit();
    });
    window.addEventListener("mouseup", function (e) {
      var d = self.drag;
      if (!d) return;
      self.drag = null;
      if (d.moved) {
        var a = self.toData(Math.min(d.px, d.qx), Math.max(d.py, d.qy)) || { x: self.x0, y: self.y0 };
        var b = self.toData(Math.max(d.px, d.qx), Math.min(d.py, d.qy)) || { x: self.x1, y: self.y1 };
        var lo = self.x0 + (Math.min(d.px, d.qx) - M.left) / (self.W - M.left - M.right) * (self.x1 - self.x0);
        var hi = self.x0 + (Math.max(d.px, d.qx) - M.left) / (self.W - M.left - M.right) * (self.x1 - self.x0);
        self.zoom(lo, hi, a.y, b.y);
      } else {
        self.blit();
      }
    });
    c.addEventListener("dblclick", function (e) { e.preventDefault(); self.reset(); });
    c.addEventListener("wheel", function (e) {
      e.preventDefault();
      var p = pos(e), at = self.toData(p[0], p[1]);
      if (!at) return;
      var f = e.deltaY > 0 ? 1.25 : 0.8;
      self.zoom(at.x - (at.x - self.x0) * f, at.x + (self.x1 - at.x) * f,
        at.y - (at.y - self.y0) * f, at.y + (self.y1 - at.y) * f);
    }, { passive: false });
  };

  var plots = [];
  function linked(plot) {
    return plots.filter(function (q) { return !q.equal && q.linkTime; }).indexOf(plot) >= 0 ?
      plots.filter(function (q) { return !q.equal && q.linkTime; }) : [plot];
  }

  // ------------------------------------------------------------------ the report's plots
  function color(k) { return COLORS[k % COLORS.length]; }
  function name(r, k, what) { return single ? what : (replays[k] ? replays[k].label : "run " + (k + 1)) + ": " + what; }
  function has(a) { return a.some(finite); }

  // truth, reference and (one run) estimate of one quantity, for every run
  function trio(keys, extra) {
    var lines = [];
    runs.forEach(function (r, k) {
      if (has(r[keys[1]])) lines.push({ x: r.t, y: r[keys[1]], color: single ? REF : color(k), dash: [6, 4], width: 1.1, label: name(r, k, "reference") });
      if (single && keys[2] && has(r[keys[2]])) lines.push({ x: r.t, y: r[keys[2]], color: EST, width: 0.9, alpha: 0.85, label: name(r, k, "estimate") });
      lines.push({ x: r.t, y: r[keys[0]], color: color(k), width: 1.5, label: name(r, k, "truth") });
    });
    return lines.concat(extra || []);
  }
  function legendOf(lines) {
    var seen = {}, out = [];
    lines.forEach(function (l) {
      if (seen[l.label]) return;
      seen[l.label] = 1;
      out.push({ label: l.label, color: l.color, style: l.kind === "points" ? "dot" : l.dash ? "dash" : "" });
    });
    return out;
  }
  function stacked(nameOf, panels) {
    var all = [];
    panels.forEach(function (p) { all = all.concat(p.lines || []); });
    var legend = legendOf(all);
    panels.forEach(function (p) {
      (p.hlines || []).forEach(function (h) {
        if (h.label && !legend.some(function (e) { return e.label === h.label; })) legend.push({ label: h.label, color: h.color || LIMIT, style: "dot" });
      });
      if (p.bandLabel && p.bands && p.bands.length) legend.push({ label: p.bandLabel, color: LIMIT, style: "box" });
    });
    return { name: nameOf, panels: panels, legend: legend };
  }
  function valveLabel(k, i) {  // flatfloor.analysis.figures.valve_labels, e.g. "f0 +y ↺"
    var names = runs[k].valve_labels;
    return names && names[i] ? names[i] : "f" + i;
  }
  function limitSpans(t, v, lim) {
    var out = [], start = null, h = t.length > 1 ? t[1] - t[0] : 0.1;
    for (var i = 0; i <= t.length; i++) {
      var at = i < t.length && finite(v[i]) && Math.abs(v[i]) >= 0.999 * lim;
      if (at && start === null) start = t[i];
      if (!at && start !== null) { out.push([start, t[i - 1] + h]); start = null; }
    }
    return out;
  }

  var SPECS = {
    ground_track: function () {
      var lines = [];
      runs.forEach(function (r, k) {
        if (has(r.rx)) lines.push({ x: r.rx, y: r.ry, color: single ? REF : color(k), dash: [6, 4], width: 1.1, label: name(r, k, "reference") });
        if (single && has(r.ex)) lines.push({ x: r.ex, y: r.ey, color: EST, width: 0.9, alpha: 0.85, label: name(r, k, "estimate") });
        lines.push({ x: r.x, y: r.y, color: color(k), width: 1.6, label: name(r, k, "truth") });
      });
      var s = stacked("ground_track", [{ ylabel: "y [m]", lines: lines }]);
      s.equal = true; s.xlabel = "x [m]";
      return s;
    },
    coordinates: function () {
      return stacked("coordinates", [
        { ylabel: "x [m]", lines: trio(["x", "rx", "ex"]) },
        { ylabel: "y [m]", lines: trio(["y", "ry", "ey"]) },
        { ylabel: "θ [deg]", lines: trio(["th", "rth", "eth"]) }]);
    },
    velocities: function () {
      return stacked("velocities", [
        { ylabel: "ẋ [m/s]", lines: trio(["vx", "rvx", "evx"]) },
        { ylabel: "ẏ [m/s]", lines: trio(["vy", "rvy", "evy"]) },
        { ylabel: "θ̇ [deg/s]", lines: trio(["om", "rom", "eom"]) }]);
    },
    wheel: function () {
      var tau = [], speed = [], lim = runs[0].wheel_limit;
      runs.forEach(function (r, k) {
        tau.push({ x: r.t, y: r.tau, color: single ? "#2a9d8f" : color(k), kind: "step", width: 1.1, label: name(r, k, "τ commanded") });
        if (single && has(r.mw)) speed.push({ x: r.t, y: r.mw, color: RAW, kind: "points", label: name(r, k, "encoder (raw)") });
        if (single && has(r.ew)) speed.push({ x: r.t, y: r.ew, color: EST, width: 1.0, label: name(r, k, "estimate") });
        speed.push({ x: r.t, y: has(r.w) ? r.w : r.mw, color: color(k), width: 1.3, label: name(r, k, "truth") });
      });
      // the limit lines when the speeds reach half of it (WHEEL_LIMIT_NEAR of the figures),
      // otherwise the axis spans the speeds and the legend says the limit is off the scale
      var top = 0;
      speed.forEach(function (l) { l.y.forEach(function (v) { if (finite(v)) top = Math.max(top, Math.abs(v)); }); });
      var near = top >= lim / 2, limit = "limit ±" + lim.toFixed(1) + " rad/s" + (near ? "" : " (off the scale)");
      var panel = { ylabel: "ω_w [rad/s]", lines: speed };
      if (near) panel.hlines = [{ y: lim, label: limit, always: true }, { y: -lim, label: limit, always: true }];
      var spec = stacked("wheel", [{ ylabel: "τ [N m]", lines: tau }, panel]);
      if (!near) spec.legend.push({ label: limit, color: LIMIT, style: "dot" });
      return spec;
    },
    errors: function () {
      var exy = [], track = [], eth = [];
      runs.forEach(function (r, k) {
        exy.push({ x: r.t, y: r.exy, color: single ? "#c0392b" : color(k), width: 1.1, label: name(r, k, "e_xy = ‖(x, y) − (x_ref, y_ref)‖") });
        track.push({ x: r.t, y: r.along, color: single ? "#1f6feb" : color(k), width: 1.1, label: name(r, k, "along-track (+ ahead)") });
        track.push({ x: r.t, y: r.cross, color: single ? "#e8871e" : color(k), width: 1.1, dash: single ? null : [4, 3], label: name(r, k, "cross-track (+ left)") });
        eth.push({ x: r.t, y: r.eth_err, color: single ? "#8e5ad7" : color(k), width: 1.1, label: name(r, k, "e_θ = |θ − θ_ref|") });
      });
      return stacked("errors", [{ ylabel: "e_xy [cm]", lines: exy, ymin: 0 },
        { ylabel: "along, cross [cm]", lines: track, hlines: [{ y: 0, color: "#9aa3ad", dash: [] }] },
        { ylabel: "e_θ [deg]", lines: eth, ymin: 0 }]);
    },
    thrusters: function () {
      var panels = [];
      runs.forEach(function (r, k) {
        var rows = r.valves.map(function (spans, i) {
          return { label: valveLabel(k, i), spans: spans, ends: spans.map(function (s) { return s[1]; }),
            color: single ? COLORS[i % 4] : color(k) };
        });
        panels.push({ ylabel: single ? "" : name(r, k, "valves"), rows: rows });
      });
      var s = { name: "thrusters", panels: panels, legend: [] };
      var t0 = Infinity, t1 = -Infinity;
      runs.forEach(function (r) { if (r.t.length) { t0 = Math.min(t0, r.t[0]); t1 = Math.max(t1, r.t[r.t.length - 1]); } });
      if (isFinite(t0)) s.xrange = [t0, t1 > t0 ? t1 : t0 + 1];
      s.panelHeight = 26 + 17 * (runs[0].valves.length || 1);
      return s;
    },
    floor_wheel: function () {
      var force = [], torque = [], mom = [], bands = [], lim = null;
      runs.forEach(function (r, k) {
        var L = r.load;
        if (!L) return;
        lim = lim === null ? L.limit : lim;
        if (single) {
          force.push({ x: r.t, y: L.fx, color: COLORS[0], width: 0.9, label: "F_x" });
          force.push({ x: r.t, y: L.fy, color: EST, width: 0.9, label: "F_y" });
          force.push({ x: r.t, y: L.f, color: REF, width: 0.8, alpha: 0.6, label: "|F|" });
        } else {
          force.push({ x: r.t, y: L.f, color: color(k), width: 1.0, label: name(r, k, "|F|") });
        }
        torque.push({ x: r.t, y: L.torque, color: single ? "#2a9d8f" : color(k), width: 0.9, label: name(r, k, "floor torque") });
        mom.push({ x: r.t, y: L.momentum, color: color(k), width: 1.2, label: name(r, k, "I_w ω_w") });
        bands = bands.concat(limitSpans(r.t, L.momentum, L.limit));
      });
      if (lim === null) return null;
      var label = "limit ±I_w ω_max = ±" + lim.toFixed(2) + " N m s";
      return stacked("floor_wheel", [
        { ylabel: "floor force [N]", lines: force },
        { ylabel: "floor torque [N m]", lines: torque },
        { ylabel: "momentum [N m s]", lines: mom, ylim: [-1.15 * lim, 1.15 * lim], bands: bands,
          bandLabel: "at the limit", hlines: [{ y: lim, label: label }, { y: -lim, label: label }] }]);
    }
  };

  document.querySelectorAll("figure.plot[data-plot]").forEach(function (fig) {
    if (!runs.length) return;
    var make = SPECS[fig.getAttribute("data-plot")];
    var spec = make ? make() : null;
    if (!spec) { fig.style.display = "none"; return; }
    var plot = new Plot(fig, spec);
    plot.linkTime = !spec.equal;
    plots.push(plot);
  });
  function drawAll() { plots.forEach(function (p) { p.draw(); }); }
  var pending = null;
  window.addEventListener("resize", function () {
    if (pending) window.cancelAnimationFrame(pending);
    pending = window.requestAnimationFrame(function () { pending = null; drawAll(); });
  });
  drawAll();

  // for scripts and tests: the plots by name (their time span, zoom, reset, points drawn)
  window.flatfloorPlots = {
    names: function () { return plots.map(function (p) { return p.name; }); },
    get: function (n) { return plots.filter(function (p) { return p.name === n; })[0] || null; },
    all: plots
  };
})();
