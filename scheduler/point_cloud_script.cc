// The point-cloud viewer of the scene and job pages: a small WebGL renderer
// of its own (points with their colours, camera frusta and the path through
// the camera centres as lines) and orbit controls. It draws nothing but
// points and lines, which plain WebGL 1 does in a page of script, so it
// carries no library to vendor, update and license, and it needs no network:
// the script is part of the page, the data comes from /api/jobs/JOB/cloud.
// OpenCV axes as everywhere in fleetcal: a camera looks along +z, y points
// down, so the world's up is -y.
#include "scheduler/point_cloud_html.h"

namespace fleetcal::scheduler::web {

namespace {

const char kViewer[] = R"JS(
(function () {
  var canvas = document.getElementById("cloud"), note = document.getElementById("cloud-count");
  if (!canvas) return;
  function say(text, state) { note.textContent = text; canvas.dataset.state = state; }
  var gl = canvas.getContext("webgl", {antialias: false, preserveDrawingBuffer: true});
  if (!gl) { say("this browser has no WebGL: download the PLY instead", "no-webgl"); return; }
  var BACKGROUND = [0.13, 0.14, 0.16], FRUSTUM = [1.0, 0.62, 0.1];
  function compile(type, source) {
    var s = gl.createShader(type);
    gl.shaderSource(s, source);
    gl.compileShader(s);
    return s;
  }
  var program = gl.createProgram();
  gl.attachShader(program, compile(gl.VERTEX_SHADER,
    "attribute vec3 p; attribute vec3 c; uniform mat4 m; uniform float size; varying vec3 v;" +
    "void main() { gl_Position = m * vec4(p, 1.0); gl_PointSize = size; v = c; }"));
  gl.attachShader(program, compile(gl.FRAGMENT_SHADER,
    "precision mediump float; varying vec3 v; void main() { gl_FragColor = vec4(v, 1.0); }"));
  gl.linkProgram(program);
  gl.useProgram(program);
  var attrP = gl.getAttribLocation(program, "p"), attrC = gl.getAttribLocation(program, "c");
  var uniM = gl.getUniformLocation(program, "m"), uniSize = gl.getUniformLocation(program, "size");

  function buffer(data) {
    var b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }
  function mesh(positions, colors) {
    return {p: buffer(new Float32Array(positions)), c: buffer(new Float32Array(colors)),
            n: positions.length / 3};
  }
  function bind(m) {
    gl.bindBuffer(gl.ARRAY_BUFFER, m.p);
    gl.enableVertexAttribArray(attrP);
    gl.vertexAttribPointer(attrP, 3, gl.FLOAT, false, 0, 0);
    gl.bindBuffer(gl.ARRAY_BUFFER, m.c);
    gl.enableVertexAttribArray(attrC);
    gl.vertexAttribPointer(attrC, 3, gl.FLOAT, false, 0, 0);
  }

  // Column-major 4x4 matrices, as WebGL takes them.
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function unit(a) { var n = Math.sqrt(dot(a, a)) || 1; return [a[0] / n, a[1] / n, a[2] / n]; }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), d = near - far;
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / d, -1, 0, 0, 2 * far * near / d, 0];
  }
  function lookAt(eye, target, up) {
    var z = unit(sub(eye, target)), x = unit(cross(up, z)), y = cross(z, x);
    return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
            -dot(x, eye), -dot(y, eye), -dot(z, eye), 1];
  }
  function multiply(a, b) {
    var o = new Array(16);
    for (var c = 0; c < 4; ++c)
      for (var r = 0; r < 4; ++r) {
        var s = 0;
        for (var k = 0; k < 4; ++k) s += a[k * 4 + r] * b[c * 4 + k];
        o[c * 4 + r] = s;
      }
    return o;
  }

  // Where the view looks: the median of the points, and a radius that holds
  // nine in ten of them and every camera (a few far points, sky depth, must
  // not shrink the scene to a dot).
  function median(values) { var s = values.slice().sort(function (a, b) { return a - b; }); return s[s.length >> 1] || 0; }
  function frame(d) {
    var P = d.positions, n = P.length / 3, axis = [[], [], []];
    for (var i = 0; i < n; ++i) for (var a = 0; a < 3; ++a) axis[a].push(P[3 * i + a]);
    var centre = [median(axis[0]), median(axis[1]), median(axis[2])], dist = [];
    for (i = 0; i < n; ++i) dist.push(Math.sqrt(dot(sub([P[3 * i], P[3 * i + 1], P[3 * i + 2]], centre), sub([P[3 * i], P[3 * i + 1], P[3 * i + 2]], centre))));
    dist.sort(function (a, b) { return a - b; });
    var radius = dist[Math.floor(0.9 * (dist.length - 1))] || 1;
    d.cameras.forEach(function (c) { radius = Math.max(radius, Math.sqrt(dot(sub(c.centre, centre), sub(c.centre, centre)))); });
    return {target: centre, radius: radius || 1};
  }

  // A frustum per camera (apex at the centre, a 4:3 image plane at depth
  // `size` along the camera's +z, a tick on its top edge for up) and the
  // path through the centres, as line segments.
  function frusta(cameras, size) {
    var P = [], C = [];
    function world(cam, v) {
      var R = cam.rotation, c = cam.centre;
      return [c[0] + R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
              c[1] + R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
              c[2] + R[6] * v[0] + R[7] * v[1] + R[8] * v[2]];
    }
    function line(a, b) { P.push(a[0], a[1], a[2], b[0], b[1], b[2]); C.push.apply(C, FRUSTUM.concat(FRUSTUM)); }
    var w = 0.5 * size, h = 0.375 * size;
    cameras.forEach(function (cam, k) {
      var apex = cam.centre, q = [[-w, -h, size], [w, -h, size], [w, h, size], [-w, h, size]].map(function (v) { return world(cam, v); });
      for (var i = 0; i < 4; ++i) { line(apex, q[i]); line(q[i], q[(i + 1) % 4]); }
      line(world(cam, [0, -h, size]), world(cam, [0, -1.6 * h, size]));
      if (k > 0) line(cameras[k - 1].centre, apex);
    });
    return mesh(P, C);
  }

  // The first view: from behind, right of and above the first camera (yaw
  // turns about the up axis from +z), so the street runs away from the reader
  // across the canvas rather than straight into it.
  var points = null, lines = null, view = null, yaw = 2.2, pitch = 0.55, zoom = 1.7;
  function draw() {
    var dpr = window.devicePixelRatio || 1, w = canvas.clientWidth * dpr, h = canvas.clientHeight * dpr;
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(BACKGROUND[0], BACKGROUND[1], BACKGROUND[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!points) return;
    gl.enable(gl.DEPTH_TEST);
    var r = view.radius * zoom, t = view.target;
    var eye = [t[0] + r * Math.cos(pitch) * Math.sin(yaw), t[1] - r * Math.sin(pitch), t[2] + r * Math.cos(pitch) * Math.cos(yaw)];
    var m = multiply(perspective(0.9, canvas.width / canvas.height, r * 0.01, r * 20), lookAt(eye, t, [0, -1, 0]));
    gl.uniformMatrix4fv(uniM, false, new Float32Array(m));
    gl.uniform1f(uniSize, 2 * dpr);
    bind(points);
    gl.drawArrays(gl.POINTS, 0, points.n);
    if (lines.n) { bind(lines); gl.drawArrays(gl.LINES, 0, lines.n); }
    canvas.dataset.frames = (+canvas.dataset.frames || 0) + 1;
  }
  var pending = false;
  function redraw() { if (!pending) { pending = true; requestAnimationFrame(function () { pending = false; draw(); }); } }

  // Orbit controls: drag turns the view about the target, shift-drag or the
  // right button moves the target, the wheel zooms.
  var drag = null;
  canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
  canvas.addEventListener("pointerdown", function (e) {
    drag = {x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2};
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointerup", function () { drag = null; });
  canvas.addEventListener("pointermove", function (e) {
    if (!drag || !view) return;
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      var s = view.radius * zoom * 0.002, right = [Math.cos(yaw), 0, -Math.sin(yaw)];
      view.target = [view.target[0] - s * dx * right[0], view.target[1] - s * dy, view.target[2] - s * dx * right[2]];
    } else {
      yaw -= dx * 0.01;
      pitch = Math.max(-1.5, Math.min(1.5, pitch + dy * 0.01));
    }
    redraw();
  });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    zoom = Math.max(0.05, Math.min(50, zoom * Math.exp(e.deltaY * 0.001)));
    redraw();
  }, {passive: false});
  window.addEventListener("resize", redraw);

  say("loading the point cloud...", "loading");
  fetch(canvas.dataset.api)
    .then(function (r) { return r.json().then(function (d) { if (!r.ok) throw new Error(d.error ? d.error.message : "HTTP " + r.status); return d; }); })
    .then(function (d) {
      var colors = new Array(d.colors.length);
      for (var i = 0; i < d.colors.length; ++i) colors[i] = d.colors[i] / 255;
      points = mesh(d.positions, colors);
      view = frame(d);
      lines = frusta(d.cameras, 0.08 * view.radius);
      canvas.dataset.points = d.points_shown;
      var text = d.points_shown + " of " + d.points_total + " points shown, " + d.cameras.length + " cameras";
      if (d.cameras_error) text += " (cameras: " + d.cameras_error + ")";
      say(text, "drawn");
      draw();
    })
    .catch(function (e) { say("cannot show the point cloud: " + e.message, "error"); });
})();
)JS";

}  // namespace

std::string PointCloudViewerScript() { return std::string("<script>") + kViewer + "</script>"; }

}  // namespace fleetcal::scheduler::web
