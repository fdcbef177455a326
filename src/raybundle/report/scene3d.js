/* raybundle's 3-D view of a reconstruction, for the HTML report: WebGL 1 and nothing else.

   Reads the JSON payload in <script id="rb-scene"> (raybundle.report.scene3d.scene_payload) and draws it into
   <div id="fig-scene">: clouds as gl.POINTS, frusta as gl.LINES, the mesh as shaded triangles. Drag to orbit,
   right-drag or shift-drag to pan, scroll to zoom, double-click to reset; hovering a camera centre names it. The
   first frame draws each cloud's first points (a uniform sample: the payload's order is random), the next frame
   all of them. window.rbScene resolves after the first frame and its .complete after the whole; the element's
   rbScene property tells tests what was drawn. */
(function () {
  'use strict';
  var el = document.getElementById('fig-scene');
  var spec = JSON.parse(document.getElementById('rb-scene').textContent);
  var state = {drawn: {}, firstFrame: null, cameras: 0, names: [], frames: 0};
  var complete;

  function bytes(b64) {
    var bin = atob(b64), n = bin.length, out = new Uint8Array(n);
    for (var k = 0; k < n; k++) out[k] = bin.charCodeAt(k);
    return out;
  }
  function f32(b64) { return new Float32Array(bytes(b64).buffer); }
  function u32(b64) { return new Uint32Array(bytes(b64).buffer); }
  function hex(c) { return [parseInt(c.slice(1, 3), 16), parseInt(c.slice(3, 5), 16), parseInt(c.slice(5, 7), 16)]; }

  // ---- small vector and matrix helpers (column-major 4 × 4, as WebGL reads them)
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function unit(a) { var n = Math.sqrt(dot(a, a)) || 1; return scale(a, 1 / n); }
  function multiply(a, b) {
    var out = new Float32Array(16);
    for (var c = 0; c < 4; c++) for (var r = 0; r < 4; r++) {
      var s = 0;
      for (var k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
      out[c * 4 + r] = s;
    }
    return out;
  }
  function perspective(fovy, aspect, near, far) {
    var f = 1 / Math.tan(fovy / 2), out = new Float32Array(16);
    out[0] = f / aspect; out[5] = f; out[10] = (far + near) / (near - far); out[11] = -1;
    out[14] = 2 * far * near / (near - far);
    return out;
  }
  function lookAt(eye, target, up) {
    var z = unit(sub(eye, target)), x = unit(cross(up, z)), y = cross(z, x), out = new Float32Array(16);
    out[0] = x[0]; out[4] = x[1]; out[8] = x[2]; out[12] = -dot(x, eye);
    out[1] = y[0]; out[5] = y[1]; out[9] = y[2]; out[13] = -dot(y, eye);
    out[2] = z[0]; out[6] = z[1]; out[10] = z[2]; out[14] = -dot(z, eye);
    out[15] = 1;
    return out;
  }

  // ---- GL programs
  var FLAT_VS = 'attribute vec3 p;attribute vec3 c;uniform mat4 m;uniform float s;varying vec3 v;' +
    'void main(){gl_Position=m*vec4(p,1.0);gl_PointSize=s;v=c;}';
  var FLAT_FS = 'precision mediump float;varying vec3 v;uniform float round;void main(){' +
    'vec2 d=gl_PointCoord-vec2(0.5);if(round>0.5&&dot(d,d)>0.25)discard;gl_FragColor=vec4(v,1.0);}';
  var LINE_FS = 'precision mediump float;varying vec3 v;void main(){gl_FragColor=vec4(v,1.0);}';
  var MESH_VS = 'attribute vec3 p;attribute vec3 c;attribute vec3 n;uniform mat4 m;uniform vec3 eye;' +
    'varying vec3 v;void main(){gl_Position=m*vec4(p,1.0);' +
    'float d=abs(dot(normalize(n),normalize(eye-p)));v=c*(0.35+0.65*d);}';

  function program(gl, vs, fs) {
    function shader(type, src) {
      var s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    }
    var p = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }
  function buffer(gl, data, target) {
    var b = gl.createBuffer();
    gl.bindBuffer(target || gl.ARRAY_BUFFER, b);
    gl.bufferData(target || gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    return b;
  }
  function solid(count, rgb) {
    var out = new Uint8Array(3 * count);
    for (var k = 0; k < count; k++) { out[3 * k] = rgb[0]; out[3 * k + 1] = rgb[1]; out[3 * k + 2] = rgb[2]; }
    return out;
  }
  function normals(pos, faces) {
    var n = new Float32Array(pos.length);
    for (var f = 0; f < faces.length; f += 3) {
      var a = 3 * faces[f], b = 3 * faces[f + 1], c = 3 * faces[f + 2];
      var u = [pos[b] - pos[a], pos[b + 1] - pos[a + 1], pos[b + 2] - pos[a + 2]];
      var w = [pos[c] - pos[a], pos[c + 1] - pos[a + 1], pos[c + 2] - pos[a + 2]];
      var x = cross(u, w);
      for (var q = 0; q < 3; q++) { n[a + q] += x[q]; n[b + q] += x[q]; n[c + q] += x[q]; }
    }
    return n;
  }

  // ---- the page's controls: layer toggles, the colour bar, the hovered camera's name
  function overlay(layers, cams, redraw) {
    var box = document.createElement('div');
    box.className = 'rb-legend';
    layers.forEach(function (layer) {
      var label = document.createElement('label'), input = document.createElement('input');
      input.type = 'checkbox';
      input.checked = true;
      input.addEventListener('change', function () { layer.visible = input.checked; redraw(); });
      label.appendChild(input);
      label.appendChild(document.createTextNode(' ' + layer.label));
      box.appendChild(label);
    });
    el.appendChild(box);
    if (cams) {
      var bar = document.createElement('div');
      bar.className = 'rb-colorbar';
      bar.innerHTML = '<span>registration order</span><i style="background:linear-gradient(90deg,' +
        cams.scale.join(',') + ')"></i><span>1</span><span>' + cams.count + '</span>';
      el.appendChild(bar);
    }
    var tip = document.createElement('div');
    tip.className = 'rb-tip';
    el.appendChild(tip);
    return tip;
  }

  function start(resolveFirst) {
    var canvas = document.createElement('canvas');
    el.appendChild(canvas);
    var gl = null;
    try {
      gl = canvas.getContext('webgl', {antialias: true, preserveDrawingBuffer: true}) ||
        canvas.getContext('experimental-webgl', {preserveDrawingBuffer: true});
    } catch (e) { gl = null; }
    if (!gl) {
      el.insertAdjacentHTML('beforeend', '<p class="rb-nogl">This browser has no WebGL: the 3-D view cannot be ' +
        'drawn. The figures below do not need it.</p>');
      el.rbScene = state;
      resolveFirst();
      complete();
      return;
    }
    var flat = program(gl, FLAT_VS, FLAT_FS), lines = program(gl, FLAT_VS, LINE_FS);
    var shaded = spec.mesh ? program(gl, MESH_VS, LINE_FS) : null;
    var layers = [];
    if (spec.mesh) {
      var mpos = f32(spec.mesh.positions), faces = u32(spec.mesh.faces);
      var mcol = spec.mesh.colors ? bytes(spec.mesh.colors) : solid(mpos.length / 3, [184, 194, 204]);
      var mnrm = normals(mpos, faces), wide = gl.getExtension('OES_element_index_uint'), idx = null;
      if (wide || mpos.length / 3 <= 65535) {
        idx = buffer(gl, wide ? faces : new Uint16Array(faces), gl.ELEMENT_ARRAY_BUFFER);
      } else {  // no 32-bit indices: unroll the triangles
        var p2 = new Float32Array(faces.length * 3), n2 = new Float32Array(faces.length * 3);
        var c2 = new Uint8Array(faces.length * 3);
        for (var f = 0; f < faces.length; f++) for (var q = 0; q < 3; q++) {
          p2[3 * f + q] = mpos[3 * faces[f] + q];
          n2[3 * f + q] = mnrm[3 * faces[f] + q];
          c2[3 * f + q] = mcol[3 * faces[f] + q];
        }
        mpos = p2; mnrm = n2; mcol = c2;
      }
      layers.push({kind: 'mesh', id: 'mesh', label: spec.mesh.label, visible: true, count: spec.mesh.count,
        pos: buffer(gl, mpos), col: buffer(gl, mcol), nrm: buffer(gl, mnrm), idx: idx, wide: !!wide,
        vertices: mpos.length / 3});
    }
    spec.clouds.forEach(function (c) {
      var pos = f32(c.positions);
      layers.push({kind: 'points', id: c.id, label: c.label, visible: true, count: c.count, first: c.first,
        size: c.size, pos: buffer(gl, pos), col: buffer(gl, c.colors ? bytes(c.colors) : solid(c.count, c.color))});
    });
    var cams = spec.cameras, centres = null;
    if (cams) {
      var seg = f32(cams.segments);
      centres = f32(cams.centres);
      layers.push({kind: 'lines', id: 'cameras', label: cams.label, visible: true, count: seg.length / 3,
        pos: buffer(gl, seg), col: buffer(gl, bytes(cams.segment_colors)),
        cpos: buffer(gl, centres), ccol: buffer(gl, bytes(cams.centre_colors)), centres: cams.count});
      state.cameras = cams.count;
      state.names = cams.names;
    }
    var bg = hex(spec.background);
    // ---- the orbit camera: eye = target + distance · (cos p (cos y e1 + sin y e2) + sin p up)
    var up = unit(spec.view.up), e1 = sub(spec.view.eye, scale(up, dot(spec.view.eye, up)));
    if (dot(e1, e1) < 1e-6) e1 = Math.abs(up[0]) < 0.9 ? cross(up, [1, 0, 0]) : cross(up, [0, 1, 0]);
    e1 = unit(e1);
    var e2 = cross(up, e1), fov = spec.view.fov_deg * Math.PI / 180;
    var home = {target: [0, 0, 0], distance: 0.95 * spec.radius / Math.tan(fov / 2), yaw: 0,
      pitch: Math.asin(Math.max(-0.99, Math.min(0.99, dot(unit(spec.view.eye), up))))};
    var view = {target: home.target.slice(), distance: home.distance, yaw: home.yaw, pitch: home.pitch};
    function eye() {
      var cp = Math.cos(view.pitch), d = add(scale(add(scale(e1, Math.cos(view.yaw)), scale(e2, Math.sin(view.yaw))),
        cp), scale(up, Math.sin(view.pitch)));
      return add(view.target, scale(d, view.distance));
    }
    var full = false, queued = false, mvp = null;
    function resize() {
      var ratio = window.devicePixelRatio || 1, w = el.clientWidth || 800, h = el.clientHeight || 600;
      canvas.style.width = w + 'px';
      canvas.style.height = h + 'px';
      if (canvas.width !== Math.round(w * ratio) || canvas.height !== Math.round(h * ratio)) {
        canvas.width = Math.round(w * ratio);
        canvas.height = Math.round(h * ratio);
      }
    }
    function attrib(prog, name, buf, size, type, normalized) {
      var loc = gl.getAttribLocation(prog, name);
      if (loc < 0) return;
      gl.bindBuffer(gl.ARRAY_BUFFER, buf);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, type, normalized, 0, 0);
    }
    function draw() {
      queued = false;
      resize();
      var ratio = window.devicePixelRatio || 1, e = eye();
      var near = Math.max(view.distance * 0.005, 1e-6 * spec.radius), far = view.distance + 6 * spec.radius;
      mvp = multiply(perspective(fov, canvas.width / Math.max(canvas.height, 1), near, far),
        lookAt(e, view.target, up));
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(bg[0] / 255, bg[1] / 255, bg[2] / 255, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.enable(gl.DEPTH_TEST);
      layers.forEach(function (L) {
        if (!L.visible) return;
        var prog = L.kind === 'mesh' ? shaded : L.kind === 'lines' ? lines : flat;
        gl.useProgram(prog);
        gl.uniformMatrix4fv(gl.getUniformLocation(prog, 'm'), false, mvp);
        attrib(prog, 'p', L.pos, 3, gl.FLOAT, false);
        attrib(prog, 'c', L.col, 3, gl.UNSIGNED_BYTE, true);
        if (L.kind === 'mesh') {
          gl.uniform3fv(gl.getUniformLocation(prog, 'eye'), new Float32Array(e));
          attrib(prog, 'n', L.nrm, 3, gl.FLOAT, false);
          if (L.idx) {
            gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, L.idx);
            gl.drawElements(gl.TRIANGLES, 3 * L.count, L.wide ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT, 0);
          } else {
            gl.drawArrays(gl.TRIANGLES, 0, L.vertices);
          }
          state.drawn.mesh = L.count;
        } else if (L.kind === 'points') {
          var n = full ? L.count : L.first;
          gl.uniform1f(gl.getUniformLocation(prog, 's'), L.size * ratio);
          gl.uniform1f(gl.getUniformLocation(prog, 'round'), L.size >= 3 ? 1 : 0);
          gl.drawArrays(gl.POINTS, 0, n);
          state.drawn[L.id] = n;
        } else {
          gl.drawArrays(gl.LINES, 0, L.count);
          gl.useProgram(flat);
          gl.uniformMatrix4fv(gl.getUniformLocation(flat, 'm'), false, mvp);
          gl.uniform1f(gl.getUniformLocation(flat, 's'), 5 * ratio);
          gl.uniform1f(gl.getUniformLocation(flat, 'round'), 1);
          attrib(flat, 'p', L.cpos, 3, gl.FLOAT, false);
          attrib(flat, 'c', L.ccol, 3, gl.UNSIGNED_BYTE, true);
          gl.drawArrays(gl.POINTS, 0, L.centres);
          state.drawn.cameras = L.centres;
        }
      });
      state.frames += 1;
    }
    function redraw() {
      if (!queued) { queued = true; window.requestAnimationFrame(draw); }
    }
    var tip = overlay(layers, cams, redraw);
    el.rbScene = state;

    // ---- interaction
    var drag = null;
    canvas.addEventListener('contextmenu', function (ev) { ev.preventDefault(); });
    canvas.addEventListener('pointerdown', function (ev) {
      drag = {x: ev.clientX, y: ev.clientY, pan: ev.button === 2 || ev.shiftKey};
      if (canvas.setPointerCapture) canvas.setPointerCapture(ev.pointerId);
      ev.preventDefault();
    });
    canvas.addEventListener('pointerup', function () { drag = null; });
    canvas.addEventListener('pointercancel', function () { drag = null; });
    canvas.addEventListener('pointermove', function (ev) {
      if (!drag) { hover(ev); return; }
      var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
      drag.x = ev.clientX; drag.y = ev.clientY;
      if (drag.pan) {
        var h = el.clientHeight || 600, per = 2 * view.distance * Math.tan(fov / 2) / h;
        var fwd = unit(sub(view.target, eye())), right = unit(cross(fwd, up)), upv = cross(right, fwd);
        view.target = add(view.target, add(scale(right, -dx * per), scale(upv, dy * per)));
      } else {
        view.yaw -= dx * 0.008;
        view.pitch = Math.max(-1.55, Math.min(1.55, view.pitch + dy * 0.008));
      }
      tip.style.display = 'none';
      redraw();
    });
    canvas.addEventListener('wheel', function (ev) {
      ev.preventDefault();
      view.distance *= Math.exp(Math.max(-1, Math.min(1, ev.deltaY * 0.0015)));
      redraw();
    }, {passive: false});
    canvas.addEventListener('dblclick', function () {
      view.target = home.target.slice(); view.distance = home.distance; view.yaw = home.yaw;
      view.pitch = home.pitch;
      redraw();
    });
    // Where camera k's centre is on the canvas, in CSS pixels from its top-left corner (null behind the eye).
    function onScreen(k) {
      var rect = canvas.getBoundingClientRect(), x = centres[3 * k], y = centres[3 * k + 1], z = centres[3 * k + 2];
      var w = mvp[3] * x + mvp[7] * y + mvp[11] * z + mvp[15];
      if (w <= 0) return null;
      return [(0.5 + 0.5 * (mvp[0] * x + mvp[4] * y + mvp[8] * z + mvp[12]) / w) * rect.width,
        (0.5 - 0.5 * (mvp[1] * x + mvp[5] * y + mvp[9] * z + mvp[13]) / w) * rect.height];
    }
    state.onScreen = function (k) { return centres && mvp ? onScreen(k) : null; };
    function hover(ev) {
      if (!centres || !mvp) return;
      var rect = canvas.getBoundingClientRect(), mx = ev.clientX - rect.left, my = ev.clientY - rect.top;
      var best = -1, bestd = 100;  // within 10 px
      for (var k = 0; k < centres.length / 3; k++) {
        var at = onScreen(k);
        if (!at) continue;
        var d = (at[0] - mx) * (at[0] - mx) + (at[1] - my) * (at[1] - my);
        if (d < bestd) { bestd = d; best = k; }
      }
      if (best < 0) { tip.style.display = 'none'; return; }
      tip.textContent = cams.names[best];
      tip.style.left = (mx + 12) + 'px';
      tip.style.top = (my + 8) + 'px';
      tip.style.display = 'block';
    }
    window.addEventListener('resize', redraw);

    // ---- first the sample, then everything
    draw();
    state.firstFrame = JSON.parse(JSON.stringify(state.drawn));
    el.setAttribute('data-scene-first', String(performance.now()));
    resolveFirst();
    window.requestAnimationFrame(function () {
      full = true;
      draw();
      complete();
    });
  }

  // Last, once every shader source and helper above is defined.
  window.rbScene = new Promise(function (resolve) {
    var done = new Promise(function (r) { complete = r; });
    done.then(function () { el.setAttribute('data-scene-complete', String(performance.now())); });
    window.rbSceneComplete = done;
    start(resolve);
  });
})();
