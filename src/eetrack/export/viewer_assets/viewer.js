// eetrack's 3D viewer: the page's script (eetrack.export.viewer). Runs after three.js's
// bundle, which defines the global THREE. The data is the JSON of viewer_data(); the world is
// Z-up, metres. window.eetrackViewer is the page's interface to tests and screenshots.
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("eetrack-data").textContent);
  const T = data.frames.length;
  const J = data.joint_names.length;
  const S = data.parts.length;
  const sceneBox = document.getElementById("scene");
  const labelBox = document.getElementById("labels");

  // ------------------------------------------------------------------ renderer, camera, scene
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (err) {  // no WebGL (disabled, or a very old browser): say so instead of a blank page
    sceneBox.textContent = "This browser cannot show the 3D view: WebGL is not available (" +
      err.message + ").";
    throw err;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  sceneBox.insertBefore(renderer.domElement, labelBox);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x14161b);
  const camera = new THREE.PerspectiveCamera(40, 1, 0.05, 500);
  camera.up.set(0, 0, 1);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  scene.add(new THREE.AmbientLight(0xffffff, 1.6));
  const sun = new THREE.DirectionalLight(0xffffff, 1.8);
  sun.position.set(3, -4, 8);
  scene.add(sun);

  function point(flat, i) {
    return flat[3 * i] === null ? null :
      new THREE.Vector3(flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]);
  }

  // the centre and size of what is tracked: the grid, the camera's start
  const lo = new THREE.Vector3(Infinity, Infinity, Infinity);
  const hi = new THREE.Vector3(-Infinity, -Infinity, -Infinity);
  data.people.forEach(function (p) {
    for (let i = 0; i < T * J; i++) {
      const v = point(p.joints, i);
      if (v) { lo.min(v); hi.max(v); }
    }
  });
  if (!isFinite(lo.x)) { lo.set(-1, -1, 0); hi.set(1, 1, 1.8); }
  const centre = lo.clone().add(hi).multiplyScalar(0.5);
  const floorZ = Math.min(0, lo.z);
  let extent = Math.max(hi.x - lo.x, hi.y - lo.y, 2);
  data.cameras.forEach(function (c) {
    const v = point(c.centre, 0);
    extent = Math.max(extent, 2 * Math.hypot(v.x - centre.x, v.y - centre.y));
  });
  const gridSize = Math.ceil(extent + 2);
  const grid = new THREE.GridHelper(gridSize, gridSize * 2, 0x59606e, 0x2c313b);
  grid.rotation.x = Math.PI / 2;  // GridHelper lies in XZ; the floor is the XY plane
  grid.position.set(Math.round(centre.x), Math.round(centre.y), floorZ);
  scene.add(grid);
  // two views: near the subject (the start) and wide, with every camera
  const views3d = {
    near: { target: new THREE.Vector3(centre.x, centre.y, (floorZ + hi.z) / 2),
      offset: new THREE.Vector3(0.55, -0.95, 0.3).multiplyScalar(
        Math.max(3.2, 1.1 * Math.max(hi.x - lo.x, hi.y - lo.y, hi.z - lo.z))) },
    wide: { target: new THREE.Vector3(centre.x, centre.y, floorZ),
      offset: new THREE.Vector3(0.45, -0.75, 0.9).multiplyScalar(Math.max(4, 1.0 * extent)) },
  };
  function lookFrom(name) {
    controls.target.copy(views3d[name].target);
    camera.position.copy(views3d[name].target).add(views3d[name].offset);
    controls.update();
  }
  lookFrom("near");

  // ------------------------------------------------------------------ people, ground truth
  const UP = new THREE.Vector3(0, 1, 0);

  function skeleton(color, size, order) {
    const group = new THREE.Group();
    const material = new THREE.MeshBasicMaterial({ color: color, depthTest: false,
      transparent: true });  // in three.js's transparent list, so drawn after the cones
    const ball = new THREE.SphereGeometry(size, 12, 8);
    const joints = [];
    for (let j = 0; j < J; j++) {
      const m = new THREE.Mesh(ball, material);
      m.renderOrder = order + 1;  // drawn last, over the translucent cones
      group.add(m);
      joints.push(m);
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position",
      new THREE.Float32BufferAttribute(new Float32Array(data.bones.length * 6), 3));
    const bones = new THREE.LineSegments(geometry,
      new THREE.LineBasicMaterial({ color: color, depthTest: false, transparent: true }));
    bones.renderOrder = order;
    group.add(bones);
    scene.add(group);
    return { group: group, joints: joints, bones: bones };
  }

  function poseSkeleton(sk, flat, t) {
    const base = t * J;
    const ok = flat[3 * base] !== null && flat[3 * (base + J - 1)] !== null;
    sk.group.visible = ok;
    if (!ok) return;
    for (let j = 0; j < J; j++) {
      sk.joints[j].position.set(flat[3 * (base + j)], flat[3 * (base + j) + 1],
        flat[3 * (base + j) + 2]);
    }
    const pos = sk.bones.geometry.attributes.position;
    data.bones.forEach(function (b, k) {
      for (let e = 0; e < 2; e++) {
        const i = 3 * (base + b[e]);
        pos.setXYZ(2 * k + e, flat[i], flat[i + 1], flat[i + 2]);
      }
    });
    pos.needsUpdate = true;
  }

  function cones(person, byPart) {
    const meshes = [];
    for (let s = 0; s < S; s++) {
      const r0 = person.cone_radii[2 * s], r1 = person.cone_radii[2 * s + 1];
      const color = byPart ? data.parts[s].color : person.color;
      const m = new THREE.Mesh(new THREE.CylinderGeometry(r1, r0, 1, 24, 1, false),
        new THREE.MeshLambertMaterial({ color: color, transparent: true, opacity: 0.5,
          depthWrite: false }));
      scene.add(m);
      meshes.push(m);
    }
    return meshes;
  }

  function poseCones(meshes, ends, t) {
    for (let s = 0; s < S; s++) {
      const a = point(ends, (t * S + s) * 2), b = point(ends, (t * S + s) * 2 + 1);
      const m = meshes[s];
      m.visible = !!(a && b);
      if (!m.visible) continue;
      const axis = b.clone().sub(a);
      const length = Math.max(axis.length(), 1e-6);
      m.position.copy(a).add(b).multiplyScalar(0.5);
      m.scale.set(1, length, 1);
      m.quaternion.setFromUnitVectors(UP, axis.divideScalar(length));
    }
  }

  let nextOrder = 0;  // the tracked skeletons over the ground truth's
  const people = data.people.map(function (p) {
    return { data: p, skeleton: skeleton(p.color, 0.028, 20 + 2 * nextOrder++), cones: cones(p, data.people.length === 1) };
  });
  const truth = data.groundtruth ? skeleton(data.groundtruth.color, 0.022, 10) : null;

  // ------------------------------------------------------------------ cameras as frusta
  data.cameras.forEach(function (c) {
    const o = point(c.centre, 0);
    const k = [0, 1, 2, 3].map(function (i) { return point(c.corners, i); });
    const pts = [];
    for (let i = 0; i < 4; i++) { pts.push(o, k[i], k[i], k[(i + 1) % 4]); }
    const g = new THREE.BufferGeometry().setFromPoints(pts);
    scene.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: 0x6fa8ff })));
    const label = document.createElement("div");
    label.className = "label";
    label.textContent = c.name;
    labelBox.appendChild(label);
    c.label = label;
    c.anchor = k[0].clone().add(k[1]).add(k[2]).add(k[3]).multiplyScalar(0.25);  // the far end
  });

  function placeLabels(w, h) {
    data.cameras.forEach(function (c) {
      const v = c.anchor.clone().project(camera);
      const seen = v.z < 1 && Math.abs(v.x) < 1.2 && Math.abs(v.y) < 1.2;
      c.label.style.display = seen ? "block" : "none";
      c.label.style.left = ((v.x + 1) / 2 * w) + "px";
      c.label.style.top = ((1 - v.y) / 2 * h) + "px";
    });
  }

  // ------------------------------------------------------------------ legend and side panel
  const legend = document.getElementById("legend");
  function legendRow(text, color, target) {
    const row = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.checked = true;
    box.addEventListener("change", function () {
      target.forEach(function (o) { o.hidden = !box.checked; });
      setFrame(frame);
    });
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = color;
    row.append(box, sw, document.createTextNode(text));
    legend.appendChild(row);
  }
  people.forEach(function (p) {
    legendRow(p.data.name, p.data.color, [p.skeleton]);
    legendRow("cones", data.people.length === 1 ? data.parts[2].color : p.data.color, [p]);
  });
  if (truth) {
    legendRow("ground truth", data.groundtruth.color, [truth]);
    // "beside": the ground truth 1 m to the right of the tracked pose, as the view is now
    const row = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.id = "beside";
    box.addEventListener("change", function () {
      const right = new THREE.Vector3().subVectors(controls.target, camera.position)
        .cross(camera.up).setZ(0);
      if (right.lengthSq() < 1e-9) right.set(1, 0, 0);
      truth.group.position.copy(box.checked ? right.normalize() : new THREE.Vector3());
      draw();
    });
    row.append(box, document.createTextNode(" ground truth beside"));
    legend.appendChild(row);
  }

  const side = document.getElementById("side");
  const views = [];
  if (data.images) {
    data.cameras.forEach(function (c, i) {
      const fig = document.createElement("figure");
      const img = document.createElement("img");
      img.alt = c.name;
      const cap = document.createElement("figcaption");
      cap.textContent = c.name;
      fig.append(img, cap);
      side.appendChild(fig);
      views.push(img);
    });
  } else {
    side.style.display = "none";
  }

  // ------------------------------------------------------------------ error plot
  const plot = document.getElementById("plot");
  const errors = data.error_mm;
  const maxErr = errors.reduce(function (m, e) { return e === null ? m : Math.max(m, e); }, 1);

  function drawPlot(t) {
    const r = window.devicePixelRatio || 1;
    const w = plot.clientWidth, h = plot.clientHeight;
    plot.width = Math.round(w * r);
    plot.height = Math.round(h * r);
    const g = plot.getContext("2d");
    g.setTransform(r, 0, 0, r, 0, 0);
    g.clearRect(0, 0, w, h);
    const x = function (i) { return 40 + (w - 50) * (T > 1 ? i / (T - 1) : 0.5); };
    const y = function (e) { return h - 14 - (h - 26) * e / maxErr; };
    g.fillStyle = "rgba(255, 60, 60, 0.55)";
    data.lost.forEach(function (lost, i) { if (lost) g.fillRect(x(i) - 1.5, 6, 3, h - 20); });
    g.strokeStyle = "#ffb347";
    g.lineWidth = 1.5;
    g.beginPath();
    let pen = false;
    errors.forEach(function (e, i) {
      if (e === null) { pen = false; return; }
      if (pen) g.lineTo(x(i), y(e)); else g.moveTo(x(i), y(e));
      pen = true;
    });
    g.stroke();
    g.fillStyle = "#9aa3b2";
    g.font = "11px system-ui, sans-serif";
    const has = errors.some(function (e) { return e !== null; });
    g.fillText(has ? Math.round(maxErr) + " mm" : "no ground truth: no error", 4, 14);
    g.fillText("0", 4, h - 12);
    g.fillText("mean joint error per frame; red: lost or not tracked", 44, h - 2);
    g.strokeStyle = "#ffffff";
    g.lineWidth = 1;
    g.beginPath();
    g.moveTo(x(t), 4);
    g.lineTo(x(t), h - 14);
    g.stroke();
  }
  plot.addEventListener("click", function (ev) {
    const rect = plot.getBoundingClientRect();
    const w = rect.width;
    const i = Math.round((ev.clientX - rect.left - 40) / (w - 50) * (T - 1));
    setFrame(Math.min(T - 1, Math.max(0, i)));
  });

  // ------------------------------------------------------------------ time
  const slider = document.getElementById("slider");
  const info = document.getElementById("frameinfo");
  const playButton = document.getElementById("play");
  slider.max = String(Math.max(0, T - 1));
  let frame = 0, playing = false, last = null, clock = 0;

  function setFrame(t) {
    frame = Math.min(T - 1, Math.max(0, t | 0));
    slider.value = String(frame);
    people.forEach(function (p) {
      poseSkeleton(p.skeleton, p.data.joints, frame);
      poseCones(p.cones, p.data.cone_ends, frame);
      if (p.skeleton.hidden) p.skeleton.group.visible = false;
      if (p.hidden) p.cones.forEach(function (m) { m.visible = false; });
    });
    if (truth) {
      poseSkeleton(truth, data.groundtruth.joints, frame);
      if (truth.hidden) truth.group.visible = false;
    }
    views.forEach(function (img, c) { img.src = data.images.cameras[c][frame]; });
    const err = errors[frame];
    info.textContent = "frame " + data.frames[frame] + "  (" + (frame + 1) + "/" + T + ")" +
      (err === null ? "" : "  " + err.toFixed(0) + " mm") + (data.lost[frame] ? "  LOST" : "");
    draw();
  }

  function draw() {
    const w = sceneBox.clientWidth, h = sceneBox.clientHeight;
    const size = renderer.getSize(new THREE.Vector2());
    if (size.x !== w || size.y !== h) {
      renderer.setSize(w, h);
      camera.aspect = w / Math.max(1, h);
      camera.updateProjectionMatrix();
    }
    renderer.render(scene, camera);
    placeLabels(w, h);
    drawPlot(frame);
  }

  slider.addEventListener("input", function () { setFrame(Number(slider.value)); });
  playButton.addEventListener("click", function () {
    playing = !playing;
    playButton.textContent = playing ? "pause" : "play";
    last = null;
    if (playing && frame === T - 1) setFrame(0);
  });
  const wideButton = document.getElementById("wide");
  wideButton.addEventListener("click", function () {
    const wide = wideButton.textContent === "cameras";
    lookFrom(wide ? "wide" : "near");
    wideButton.textContent = wide ? "subject" : "cameras";
    draw();
  });
  document.addEventListener("keydown", function (ev) {  // space: play/pause; arrows: a frame
    if (ev.target === slider && ev.key !== " ") return;  // the slider steps by itself
    const step = { ArrowRight: 1, ArrowLeft: -1, PageDown: 10, PageUp: -10 }[ev.key];
    if (ev.key === " ") playButton.click();
    else if (step) setFrame(frame + step);
    else if (ev.key === "Home" || ev.key === "End") setFrame(ev.key === "Home" ? 0 : T - 1);
    else return;
    ev.preventDefault();
  });
  controls.addEventListener("change", draw);
  window.addEventListener("resize", draw);

  function tick(now) {
    if (playing) {
      if (last !== null) clock += (now - last) / 1000 * data.fps;
      last = now;
      if (clock >= 1) {
        const step = Math.floor(clock);
        clock -= step;
        if (frame + step > T - 1) { playing = false; playButton.textContent = "play"; }
        setFrame(Math.min(T - 1, frame + step));
      }
    }
    requestAnimationFrame(tick);
  }

  // ------------------------------------------------------------------ the page's interface
  window.eetrackViewer = {
    ready: false,
    frames: T,
    setFrame: function (t) { setFrame(t); return frame; },
    frame: function () { return frame; },
    // the matrices that take a world point to the canvas: NDC = P V x, pixel of the canvas rect
    view: function () {
      draw();
      const rect = renderer.domElement.getBoundingClientRect();
      return { projection: camera.projectionMatrix.elements.slice(),
        world_to_camera: camera.matrixWorldInverse.elements.slice(),
        canvas: [rect.left, rect.top, rect.width, rect.height] };
    },
  };
  setFrame(0);
  requestAnimationFrame(tick);
  window.eetrackViewer.ready = true;
})();
