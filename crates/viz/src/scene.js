// The drawing of one frame of a swarm seen from above, shared by report.html and the live
// page (`swarmseg run --live`): both include this file, so the two pictures cannot drift
// apart. `meta` is the run's fixed data (n, groups, palette, colors, unit, lvl_unit, comm, ref,
// bridged); a frame is {tick, time, pos, lvl, center, discs, est, groups}: pos = [x0, y0, x1, …]
// in units of meta.unit (null: not shown), lvl = each robot's circle radius in units of
// meta.lvl_unit (or null), center = the circles' centre in metres (or null), discs = each
// group's abstraction disc [group, μx, μy, radius] in units of meta.unit (or null), est = each
// robot's estimated disc [group, μ̂x, μ̂y, radius] likewise (the Sec. 3.3 estimator), groups =
// each robot's group (else meta.groups), bridged = the robots a bridge owns (else
// meta.bridged).
"use strict";
function SwarmsegScene(canvas, meta) {
  var ctx = canvas.getContext("2d");
  var PAD = 12, R = 5;
  var self = {
    meta: meta, W: canvas.width, H: canvas.height, s: 1, mx: 0, my: 0,
    X: function (x) { return self.W / 2 + (x - self.mx) * self.s; },
    Y: function (y) { return self.H / 2 - (y - self.my) * self.s; }
  };
  function center(f) { return meta.ref || f.center || null; }
  self.center = center;
  // Bounds [x0, x1, y0, y1] in metres of a frame's robots, circles and (if shown) discs,
  // padded by 5 %; null when the frame has nothing to show.
  self.frameBounds = function (f, withDiscs) {
    var p = f.pos, u = meta.unit, c = center(f), i, r = 0;
    var b = [Infinity, -Infinity, Infinity, -Infinity];
    for (i = 0; i < meta.n; i++) {
      if (p[2 * i] === null) continue;
      b[0] = Math.min(b[0], p[2 * i] * u); b[1] = Math.max(b[1], p[2 * i] * u);
      b[2] = Math.min(b[2], p[2 * i + 1] * u); b[3] = Math.max(b[3], p[2 * i + 1] * u);
    }
    if (f.lvl && c) {
      for (i = 0; i < meta.n; i++) if (p[2 * i] !== null) r = Math.max(r, f.lvl[i] * meta.lvl_unit);
      b = [Math.min(b[0], c[0] - r), Math.max(b[1], c[0] + r), Math.min(b[2], c[1] - r), Math.max(b[3], c[1] + r)];
    }
    if (withDiscs && f.discs) {
      f.discs.forEach(function (d) {
        if (d[1] === null || d[2] === null || d[3] === null) return;
        var dx = d[1] * u, dy = d[2] * u, dr = d[3] * u;
        b = [Math.min(b[0], dx - dr), Math.max(b[1], dx + dr), Math.min(b[2], dy - dr), Math.max(b[3], dy + dr)];
      });
    }
    if (!(b[1] > b[0]) || !(b[3] > b[2])) return null;
    var pad = 0.05 * Math.max(b[1] - b[0], b[3] - b[2], 1);
    return [b[0] - pad, b[1] + pad, b[2] - pad, b[3] + pad];
  };
  // Show bounds b (metres) with equal scales in x and y; zoom > 1 magnifies about the centre
  // moved by (panX, panY) metres.
  self.setBounds = function (b, zoom, panX, panY) {
    self.s = Math.min((self.W - 2 * PAD) / (b[1] - b[0]), (self.H - 2 * PAD) / (b[3] - b[2])) * (zoom || 1);
    self.mx = (b[0] + b[1]) / 2 + (panX || 0); self.my = (b[2] + b[3]) / 2 + (panY || 0);
  };
  // Draw frame f; opts: links (R_com links), discs (abstraction discs), est (estimated discs,
  // faint and dashed), circles (virtual
  // circles, default on), highlight (a robot id ringed in red), label (text top left).
  self.draw = function (f, opts) {
    var p = f.pos, u = meta.unit, n = meta.n, i, j, X = self.X, Y = self.Y, s = self.s;
    var groups = f.groups || meta.groups, bridged = f.bridged || meta.bridged;
    ctx.setLineDash([]);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, self.W, self.H);
    var c = center(f);
    if (f.lvl && c && opts.circles !== false) {
      var levels = {};
      for (i = 0; i < n; i++) if (p[2 * i] !== null && f.lvl[i] > 0) levels[f.lvl[i]] = true;
      ctx.setLineDash([7, 5]);
      ctx.strokeStyle = meta.colors.circle;
      ctx.lineWidth = 1.5;
      Object.keys(levels).forEach(function (l) {
        ctx.beginPath();
        ctx.arc(X(c[0]), Y(c[1]), Number(l) * meta.lvl_unit * s, 0, 2 * Math.PI);
        ctx.stroke();
      });
      ctx.setLineDash([]);
    }
    if (opts.links && meta.comm && n <= 400) {
      var rc2 = meta.comm * meta.comm;
      ctx.strokeStyle = meta.colors.link;
      ctx.lineWidth = 1;
      ctx.beginPath();
      for (i = 0; i < n; i++) {
        if (p[2 * i] === null) continue;
        for (j = i + 1; j < n; j++) {
          if (p[2 * j] === null) continue;
          var dx = (p[2 * i] - p[2 * j]) * u, dy = (p[2 * i + 1] - p[2 * j + 1]) * u;
          if (dx * dx + dy * dy <= rc2) {
            ctx.moveTo(X(p[2 * i] * u), Y(p[2 * i + 1] * u));
            ctx.lineTo(X(p[2 * j] * u), Y(p[2 * j + 1] * u));
          }
        }
      }
      ctx.stroke();
    }
    if (opts.est && f.est) {
      // each robot's estimated disc, faint and dashed under the true ones
      ctx.save();
      ctx.globalAlpha = 0.35;
      ctx.lineWidth = 1;
      ctx.setLineDash([4, 3]);
      f.est.forEach(function (d) {
        if (d[1] === null || d[2] === null || d[3] === null) return;
        ctx.strokeStyle = meta.palette[d[0]] || "#000000";
        ctx.beginPath();
        ctx.arc(X(d[1] * u), Y(d[2] * u), d[3] * u * s, 0, 2 * Math.PI);
        ctx.stroke();
      });
      ctx.restore();
    }
    if (opts.discs && f.discs) {
      ctx.lineWidth = 2;
      f.discs.forEach(function (d) {
        if (d[1] === null || d[2] === null || d[3] === null) return;
        ctx.strokeStyle = meta.palette[d[0]] || "#000000";
        ctx.beginPath();
        ctx.arc(X(d[1] * u), Y(d[2] * u), d[3] * u * s, 0, 2 * Math.PI);
        ctx.stroke();
      });
    }
    if (meta.ref) {
      ctx.strokeStyle = "#000000";
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(X(meta.ref[0]) - 8, Y(meta.ref[1])); ctx.lineTo(X(meta.ref[0]) + 8, Y(meta.ref[1]));
      ctx.moveTo(X(meta.ref[0]), Y(meta.ref[1]) - 8); ctx.lineTo(X(meta.ref[0]), Y(meta.ref[1]) + 8);
      ctx.stroke();
    }
    for (i = 0; i < n; i++) {
      if (p[2 * i] === null) continue;
      ctx.fillStyle = meta.palette[groups[i]] || "#000000";
      ctx.beginPath();
      ctx.arc(X(p[2 * i] * u), Y(p[2 * i + 1] * u), R, 0, 2 * Math.PI);
      ctx.fill();
      if (bridged && bridged.indexOf(i) >= 0) {  // a real (bridged) body: a black ring
        ctx.strokeStyle = "#000000";
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.arc(X(p[2 * i] * u), Y(p[2 * i + 1] * u), R + 3, 0, 2 * Math.PI);
        ctx.stroke();
      }
      if (opts.highlight === i) {
        ctx.strokeStyle = "#d62728";
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.arc(X(p[2 * i] * u), Y(p[2 * i + 1] * u), R + 6, 0, 2 * Math.PI);
        ctx.stroke();
      }
    }
    ctx.fillStyle = "#000000";
    ctx.font = "13px sans-serif";
    ctx.fillText(opts.label !== undefined ? opts.label : "tick " + f.tick + "   t = " + f.time.toFixed(2) + " s", 8, 18);
  };
  // The robot drawn nearest canvas pixel (cx, cy), within 10 px; -1 if none.
  self.pick = function (f, cx, cy) {
    var best = -1, bd = 100, u = meta.unit;
    for (var i = 0; i < meta.n; i++) {
      if (f.pos[2 * i] === null) continue;
      var dx = self.X(f.pos[2 * i] * u) - cx, dy = self.Y(f.pos[2 * i + 1] * u) - cy;
      if (dx * dx + dy * dy < bd) { bd = dx * dx + dy * dy; best = i; }
    }
    return best;
  };
  return self;
}
