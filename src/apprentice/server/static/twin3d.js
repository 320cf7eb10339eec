// The digital twin in three.js, drawn from the MuJoCo model the server compiles
// (GET /api/cell): every body, geom and joint, so the arms, tables, stacks, tools,
// CNC and obstacles on screen are the ones the physics twin simulates. Joint angles
// come live with each state; a plan preview animates a ghost of the arm (and the
// board it holds) along the joint trajectory, with the swept tool path, scrub and
// replay. World frame z-up, metres; a pose is [x, y, z, roll, pitch, yaw] with
// R = Rz Ry Rx (three.js order 'ZYX'); MuJoCo quaternions are [w, x, y, z].
import * as THREE from "./vendor/three/three.module.js";
import { OrbitControls } from "./vendor/three/OrbitControls.js";

export const COLORS = {
  pending: 0x9aa3aa, // a target not built yet
  current: 0xe07b00, // the target being built
  asBuilt: 0x3d6fb0, // a finished target
  done: 0x2f9e5b, // a finished nail / screw / hole
  next: 0xd0208a, // the instance the next decision is about
  partial: 0xe0b400,
  material: 0xc8a165,
  held: 0xf0c36a,
  plan: 0x7a5cc0,
  oldPlan: 0x6c7a89,
};
const DEFAULT_SIZE = [1.0, 0.6, 0.03];

function quat(q) {
  return new THREE.Quaternion(q[1], q[2], q[3], q[0]);
}

function poseMatrix(p) {
  const m = new THREE.Matrix4();
  const q = new THREE.Quaternion().setFromEuler(new THREE.Euler(p[3], p[4], p[5], "ZYX"));
  m.compose(new THREE.Vector3(p[0], p[1], p[2]), q, new THREE.Vector3(1, 1, 1));
  return m;
}

function geometryOf(g) {
  const s = g.size;
  let geometry;
  switch (g.type) {
    case "plane":
      geometry = new THREE.PlaneGeometry(2 * (s[0] || 10), 2 * (s[1] || 10));
      break;
    case "sphere":
      geometry = new THREE.SphereGeometry(s[0], 20, 14);
      break;
    case "ellipsoid":
      geometry = new THREE.SphereGeometry(1, 20, 14);
      geometry.scale(s[0], s[1], s[2]);
      break;
    case "capsule":
      geometry = new THREE.CapsuleGeometry(s[0], 2 * s[1], 6, 16);
      geometry.rotateX(Math.PI / 2);
      break;
    case "cylinder":
      geometry = new THREE.CylinderGeometry(s[0], s[0], 2 * s[1], 24);
      geometry.rotateX(Math.PI / 2);
      break;
    case "box":
      geometry = new THREE.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]);
      break;
    case "mesh":
      if (g.vertices && g.faces) {
        geometry = new THREE.BufferGeometry();
        geometry.setAttribute("position", new THREE.Float32BufferAttribute(g.vertices, 3));
        geometry.setIndex(g.faces);
        geometry.computeVertexNormals();
        break;
      }
    // falls through: a mesh without data shows as a small box
    default:
      geometry = new THREE.BoxGeometry(0.05, 0.05, 0.05);
  }
  return geometry;
}

function softwareRenderer() {
  try {
    const gl = document.createElement("canvas").getContext("webgl2");
    if (!gl) return true;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
    const lose = gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext();
    return /swiftshader|llvmpipe|software|softpipe/i.test(name);
  } catch {
    return true;
  }
}

// One copy of (part of) the cell: bodies as nested groups, joints as pivots.
class Rig {
  constructor(cell, { only = null, material = null } = {}) {
    this.root = new THREE.Group();
    this.groups = new Map(); // body id -> {outer, content}
    this.joints = new Map(); // joint name -> {joint, pivot}
    this.bodies = new Map(); // body name -> outer group
    this.meshes = [];
    const jointsOf = new Map();
    for (const j of cell.joints) {
      if (!jointsOf.has(j.body)) jointsOf.set(j.body, []);
      jointsOf.get(j.body).push(j);
    }
    const geomsOf = new Map();
    for (const g of cell.geoms) {
      if (!geomsOf.has(g.body)) geomsOf.set(g.body, []);
      geomsOf.get(g.body).push(g);
    }
    this.groups.set(0, { outer: this.root, content: this.root });
    for (const b of cell.bodies) {
      if (b.id === 0) {
        if (!only) for (const g of geomsOf.get(0) || []) this._geom(g, b, this.root, material);
        continue;
      }
      if (only && !only(b)) continue;
      const parent = this.groups.get(b.parent) || this.groups.get(0);
      const outer = new THREE.Group();
      outer.position.set(b.pos[0], b.pos[1], b.pos[2]);
      outer.quaternion.copy(quat(b.quat));
      outer.userData.body = b;
      parent.content.add(outer);
      let inner = outer;
      for (const j of jointsOf.get(b.id) || []) {
        if (j.type !== "hinge" && j.type !== "slide") continue;
        const pivot = new THREE.Group();
        pivot.position.set(j.pos[0], j.pos[1], j.pos[2]);
        const back = new THREE.Group();
        back.position.set(-j.pos[0], -j.pos[1], -j.pos[2]);
        pivot.add(back);
        inner.add(pivot);
        this.joints.set(j.name, { joint: j, pivot, axis: new THREE.Vector3(...j.axis).normalize() });
        inner = back;
      }
      this.groups.set(b.id, { outer, content: inner });
      this.bodies.set(b.name, outer);
      for (const g of geomsOf.get(b.id) || []) this._geom(g, b, inner, material);
    }
  }

  _geom(g, body, parent, shared) {
    const [r, gr, bl, a] = g.rgba;
    const material = shared || new THREE.MeshStandardMaterial({
      color: new THREE.Color(r, gr, bl), roughness: 0.65, metalness: 0.1,
      transparent: a < 0.99, opacity: a, depthWrite: a >= 0.99,
    });
    const mesh = new THREE.Mesh(geometryOf(g), material);
    mesh.position.set(g.pos[0], g.pos[1], g.pos[2]);
    mesh.quaternion.copy(quat(g.quat));
    const label = body.component || body.device || (g.name || "").split("/")[0] || body.name;
    mesh.userData = {
      name: label, geom: g.name, family: body.role ? "workpiece" : body.device ? "device" : "scene",
      layer: body.role || null,
    };
    parent.add(mesh);
    this.meshes.push(mesh);
  }

  setJoints(names, values) {
    names.forEach((name, i) => {
      const entry = this.joints.get(name);
      if (!entry || values[i] === undefined) return;
      const q = values[i] - ((entry.joint.qpos0 && entry.joint.qpos0[0]) || 0);
      if (entry.joint.type === "hinge") entry.pivot.quaternion.setFromAxisAngle(entry.axis, q);
      else {
        const p = entry.joint.pos;
        entry.pivot.position.set(p[0] + entry.axis.x * q, p[1] + entry.axis.y * q, p[2] + entry.axis.z * q);
      }
    });
  }
}

export class Twin3D {
  constructor(container, { onPick, onHover, label } = {}) {
    this.container = container;
    this.onPick = onPick || (() => {});
    this.onHover = onHover || (() => {});
    this.label = label || null;
    this.ok = false;
    this.cell = null;
    this.rig = null;
    this.site = null;
    this.objects = new Map(); // component name -> mesh (instances; workpieces without a cell)
    this.boxBodies = new Map(); // component name -> {outer, body, meshes}
    this.ghosts = [];
    this.plans = [];
    this.playing = false;
    this.u = 0;
    this.frame = 0;
    this.summaryText = "";
    this.software = softwareRenderer();
    try {
      this.renderer = new THREE.WebGLRenderer({ antialias: !this.software, powerPreference: "low-power" });
    } catch (error) {
      container.innerHTML = '<p class="fallback">3D view unavailable (WebGL is off in this browser). ' +
        "Everything else works.</p>";
      return;
    }
    this.ok = true;
    this.renderer.setPixelRatio(this.software ? 1 : Math.min(window.devicePixelRatio || 1, 2));
    const canvas = this.renderer.domElement;
    canvas.setAttribute("role", "img");
    canvas.setAttribute("aria-label", "3D view of the robot cell");
    canvas.dataset.testid = "twin-canvas";
    container.appendChild(canvas);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xe9eef2);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.05, 200);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(-2.5, -4, 3);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.addEventListener("change", () => this.requestRender());
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8f88, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(3, -4, 8);
    this.scene.add(sun);
    const grid = new THREE.GridHelper(20, 40, 0xb0b7b2, 0xd3d8d3);
    grid.rotation.x = Math.PI / 2;
    grid.position.z = 0.002;
    this.scene.add(grid);
    this.world = new THREE.Group();
    this.scene.add(this.world);
    this.planGroup = new THREE.Group();
    this.scene.add(this.planGroup);
    this.raycaster = new THREE.Raycaster();
    this._installPointer();
    new ResizeObserver(() => this._resize()).observe(container);
    this._resize();
  }

  // -- pointer: pick on tap, name on hover ------------------------------------------
  _hit(e) {
    const el = this.renderer.domElement;
    const rect = el.getBoundingClientRect();
    const pointer = new THREE.Vector2(
      ((e.clientX - rect.left) / rect.width) * 2 - 1,
      -((e.clientY - rect.top) / rect.height) * 2 + 1,
    );
    this.raycaster.setFromCamera(pointer, this.camera);
    const hits = this.raycaster.intersectObjects(this.world.children, true);
    const hit = hits.find((h) => h.object.visible && h.object.userData && h.object.userData.name &&
      h.object.userData.family !== "scene-floor");
    return hit ? hit.object.userData : null;
  }

  _installPointer() {
    const el = this.renderer.domElement;
    let down = null;
    let hoverAt = 0;
    el.addEventListener("pointerdown", (e) => { down = [e.clientX, e.clientY]; });
    el.addEventListener("pointerup", (e) => {
      if (!down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 6) return;
      const info = this._hit(e);
      if (info) this.onPick(info);
    });
    el.addEventListener("pointermove", (e) => {
      const now = performance.now();
      if (now - hoverAt < 60 || e.buttons) return;
      hoverAt = now;
      const info = this._hit(e);
      this.onHover(info, e);
    });
    el.addEventListener("pointerleave", () => this.onHover(null));
  }

  _resize() {
    if (!this.ok) return;
    const w = this.container.clientWidth || 640;
    const h = this.container.clientHeight || 400;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  requestRender() {
    if (!this.ok || this.frame) return;
    this.frame = requestAnimationFrame((t) => this._render(t));
  }

  _render(time) {
    this.frame = 0;
    if (this.playing && this.plans.length) {
      const duration = Math.max(...this.plans.map((p) => p.duration));
      this.u = Math.min((time - this.playStart) / 1000 / duration, 1);
      if (this.onScrub) this.onScrub(this.u);
      if (this.u >= 1) this.playing = false;
    }
    for (const plan of this.plans) this._pose(plan, this.u);
    this._placeLabel();
    this.renderer.render(this.scene, this.camera);
    if (this.playing) {
      // A software rasteriser animates at ~8 frames/s to leave the CPU to the page:
      // the next decision must paint at once, the preview may be coarse.
      if (this.software) setTimeout(() => this.requestRender(), 125);
      else this.requestRender();
    }
  }

  // -- the model ----------------------------------------------------------------------
  setCell(cell) {
    if (!this.ok) return;
    this.stateKey = null;
    this.cell = cell;
    if (this.rig) this.world.remove(this.rig.root);
    this.rig = new Rig(cell);
    this.world.add(this.rig.root);
    this.boxBodies.clear();
    for (const b of cell.bodies) {
      if (!b.component) continue;
      const outer = this.rig.bodies.get(b.name);
      const meshes = this.rig.meshes.filter((m) => m.parent && (m.parent === outer || m.parent.parent === outer));
      for (const m of meshes) m.material = m.material.clone();
      this.boxBodies.set(b.component, { outer, body: b, meshes });
    }
    for (const m of this.rig.meshes) if (m.userData.geom === "floor") m.userData.family = "scene-floor";
    this._buildComponents();
    if (cell.joint_values) this._setJoints(cell.joint_values);
    this.view("cell");
  }

  setSite(site) {
    if (!this.ok) return;
    this.site = site;
    this._buildComponents();
    if (!this.cell) this.view("cell");
  }

  _buildComponents() {
    for (const mesh of this.objects.values()) this.world.remove(mesh);
    this.objects.clear();
    if (!this.site) return;
    for (const c of this.site.components) {
      if (c.family === "workpiece" && this.boxBodies.has(c.name)) continue;
      let mesh;
      if (c.family === "workpiece") {
        const [lx, ly, lz] = DEFAULT_SIZE;
        mesh = new THREE.Mesh(new THREE.BoxGeometry(lx, ly, lz),
          new THREE.MeshStandardMaterial({ color: c.layer === "target" ? COLORS.pending : COLORS.material,
            transparent: c.layer === "target", opacity: c.layer === "target" ? 0.3 : 1 }));
        mesh.userData.drop = lz / 2;
      } else {
        mesh = new THREE.Mesh(new THREE.SphereGeometry(0.025, 16, 12),
          new THREE.MeshStandardMaterial({ color: COLORS.pending }));
      }
      Object.assign(mesh.userData, { name: c.name, family: c.family, layer: c.layer, type: c.type });
      this._setPose(mesh, c.pose);
      this.world.add(mesh);
      this.objects.set(c.name, mesh);
    }
  }

  _setPose(object, pose) {
    object.position.set(pose[0], pose[1], pose[2] - (object.userData.drop || 0));
    object.rotation.set(pose[3], pose[4], pose[5], "ZYX");
  }

  _placeBox(name, pose) {
    const entry = this.boxBodies.get(name);
    if (!entry) return false;
    const m = poseMatrix(pose).multiply(poseMatrix(entry.body.centre));
    m.decompose(entry.outer.position, entry.outer.quaternion, entry.outer.scale);
    return true;
  }

  _setJoints(values) {
    if (!this.rig || !this.cell) return;
    for (const [device, q] of Object.entries(values || {})) {
      const d = this.cell.devices[device];
      if (d) this.rig.setJoints(d.joints, q);
    }
  }

  // -- live state ---------------------------------------------------------------------
  update(state) {
    if (!this.ok || !this.site) return;
    // Only a change of what the view shows costs a frame: the scene, the decision (its
    // number, version and previews) and the joint angles.
    const d = state.decision;
    const key = JSON.stringify([state.scene, state.joints || null, d ? [d.id, d.version, d.kind,
      (d.plan || {}).hash, ((d.proposal || {}).plan || {}).hash, !!((d.plan || {}).preview),
      !!(((d.proposal || {}).plan || {}).preview)] : null]);
    if (key === this.stateKey) return;
    this.stateKey = key;
    const scene = state.scene;
    const decision = state.decision;
    const highlight = scene.current || scene.suggested;
    const held = new Set(scene.devices.map((d) => d.holding).filter(Boolean));
    this.nextName = null;
    const component = decision && ((decision.parameters || {}).component ||
      (decision.proposal && decision.proposal.plan && decision.proposal.plan.component));
    if (decision && decision.instance) this.nextName = decision.instance;
    else if (component && this.site.components.some((c) => c.name === component)) this.nextName = component;
    else if (decision && decision.kind === "target") this.nextName = decision.workpiece;
    else if (highlight) this.nextName = highlight;
    const counts = { built: 0, pending: 0, held: [...held] };
    for (const c of this.site.components) {
      const pose = scene.moved[c.name] || c.pose;
      const box = this.boxBodies.get(c.name);
      if (box) {
        this._placeBox(c.name, pose);
        let color = COLORS.material;
        let opacity = 1;
        if (c.layer === "target") {
          const status = scene.targets[c.name];
          color = status === "built" ? COLORS.asBuilt : c.name === highlight ? COLORS.current : COLORS.pending;
          opacity = status === "built" ? 0.55 : c.name === highlight ? 0.45 : 0.22;
          counts[status === "built" ? "built" : "pending"] += 1;
        } else if (held.has(c.name)) color = COLORS.held;
        for (const m of box.meshes) {
          m.material.color.setHex(color);
          m.material.opacity = opacity;
          m.material.transparent = opacity < 1;
          m.material.emissive.setHex(c.name === this.nextName ? 0x3a0a28 : 0x000000);
        }
        continue;
      }
      const mesh = this.objects.get(c.name);
      if (!mesh) continue;
      this._setPose(mesh, pose);
      if (c.family !== "workpiece") {
        const done = scene.completed[c.name];
        const status = scene.targets[c.parent];
        let color = COLORS.pending;
        if (status === "built") color = COLORS.done;
        else if (done && done.length) color = COLORS.partial;
        if (c.name === this.nextName) color = COLORS.next;
        mesh.material.color.setHex(color);
        mesh.scale.setScalar(c.name === this.nextName ? 1.8 : 1);
      }
    }
    if (state.joints) this._setJoints(state.joints);
    const devices = scene.devices.map((d) => `${d.name}${d.holding ? " holding " + d.holding : ""}`).join("; ");
    this.summaryText = `Cell of ${state.job.site}: ${devices}. ` +
      `${counts.built} of ${counts.built + counts.pending} targets built` +
      (this.nextName ? `; next: ${this.nextName}.` : ".");
    this.renderer.domElement.setAttribute("aria-label", "3D view. " + this.summaryText);
    this._showPlan(decision, state);
    this.requestRender();
  }

  summary() { return this.summaryText; }

  // The name of the next instance, in a label that follows it on screen.
  _placeLabel() {
    if (!this.label) return;
    const name = this.nextName;
    const target = name && (this.objects.get(name) || (this.boxBodies.get(name) || {}).outer);
    if (!target) { this.label.hidden = true; return; }
    const p = new THREE.Vector3();
    target.getWorldPosition(p);
    p.project(this.camera);
    if (p.z > 1) { this.label.hidden = true; return; }
    const w = this.container.clientWidth;
    const h = this.container.clientHeight;
    this.label.hidden = false;
    this.label.textContent = name;
    this.label.style.left = `${((p.x + 1) / 2) * w}px`;
    this.label.style.top = `${((1 - p.y) / 2) * h}px`;
  }

  // -- camera -------------------------------------------------------------------------
  view(preset) {
    if (!this.ok) return;
    this.scene.updateMatrixWorld(true);
    const box = new THREE.Box3();
    if (preset === "work" && this.site) {
      for (const c of this.site.components) {
        if (c.layer === "target" || c.family !== "workpiece") box.expandByPoint(new THREE.Vector3(c.pose[0], c.pose[1], c.pose[2]));
      }
    } else if (preset === "tool" && this.rig && this.toolDevice) {
      const ee = this.rig.bodies.get(`${this.toolDevice}/ee`);
      if (ee) {
        const p = new THREE.Vector3();
        ee.getWorldPosition(p);
        box.expandByPoint(p.clone().addScalar(0.6));
        box.expandByPoint(p.clone().addScalar(-0.6));
      }
    }
    if (box.isEmpty()) {
      if (this.rig) {
        for (const m of this.rig.meshes) {
          if (m.userData.family !== "scene-floor" && m.geometry.type !== "PlaneGeometry") box.expandByObject(m);
        }
      } else if (this.site) {
        for (const c of this.site.components) box.expandByPoint(new THREE.Vector3(c.pose[0], c.pose[1], c.pose[2]));
      }
    }
    if (box.isEmpty()) return;
    const center = box.getCenter(new THREE.Vector3());
    const size = Math.max(box.getSize(new THREE.Vector3()).length(), 1.2);
    this.controls.target.copy(center);
    const k = preset === "tool" ? 0.9 : preset === "work" ? 0.8 : 0.62;
    this.camera.position.set(center.x - 0.55 * size * k, center.y - 1.0 * size * k, center.z + 0.75 * size * k);
    this.controls.update();
    this.requestRender();
  }

  // -- plan preview -----------------------------------------------------------------------
  _ghost(device, color) {
    const material = new THREE.MeshStandardMaterial({
      color, transparent: true, opacity: color === COLORS.plan ? 0.42 : 0.25, depthWrite: false,
      emissive: color, emissiveIntensity: 0.25,
    });
    const rig = new Rig(this.cell, { only: (b) => b.device === device, material });
    this.planGroup.add(rig.root);
    return rig;
  }

  _clearPlans() {
    for (const child of [...this.planGroup.children]) {
      this.planGroup.remove(child);
      child.traverse((o) => { if (o.geometry) o.geometry.dispose(); });
    }
    this.plans = [];
  }

  _showPlan(decision, state) {
    let current = null;
    if (decision && decision.kind === "plan") current = decision.plan;
    else if (decision && decision.proposal && decision.proposal.plan) current = decision.proposal.plan;
    const older = decision && decision.kind === "plan" ? decision.previous_plans || [] : [];
    // Keyed by the plans' content hashes: "another plan" keeps the decision's number.
    const key = current ? `${decision.id}:${current.hash || ""}:${older.map((p) => p.hash || p.alternative).join(",")}:${current.preview ? 1 : 0}` : null;
    if (key === this.planKey) return;
    this.planKey = key;
    this._clearPlans();
    this.toolDevice = current ? current.device : this.toolDevice;
    if (!current) { this.playing = false; return; }
    for (const plan of older) this._addPlan(plan, COLORS.oldPlan, state);
    this._addPlan(current, COLORS.plan, state);
    // Show the whole motion (the ghost at its goal, the path drawn): one frame. It plays
    // only when asked (Replay, or the preview slider): the view renders on change, never
    // in a loop, so the next decision paints at once.
    this.playing = false;
    this.u = 1;
    if (this.onScrub) this.onScrub(this.u);
    this.requestRender();
  }

  _addPlan(plan, color, state) {
    const path = plan.tool_path || [];
    if (path.length > 1) {
      const curve = new THREE.CatmullRomCurve3(path.map((p) => new THREE.Vector3(p[0], p[1], p[2])), false, "centripetal");
      const tube = new THREE.Mesh(new THREE.TubeGeometry(curve, Math.max(16, path.length * 12), 0.012, 8, false),
        new THREE.MeshBasicMaterial({ color, transparent: true, opacity: 0.85 }));
      this.planGroup.add(tube);
    }
    for (const p of path) {
      const dot = new THREE.Mesh(new THREE.SphereGeometry(0.022, 12, 8), new THREE.MeshBasicMaterial({ color }));
      dot.position.set(p[0], p[1], p[2]);
      this.planGroup.add(dot);
    }
    const preview = plan.preview;
    const entry = { plan, preview, duration: 1, ghost: null, held: null, path };
    if (preview && preview.q && preview.q.length && this.cell) {
      entry.ghost = this._ghost(preview.device, color);
      const times = preview.times && preview.times.length === preview.q.length ? preview.times : preview.q.map((_, i) => i);
      entry.times = times;
      entry.duration = Math.max(times[times.length - 1] - times[0], 1);
      // The held board rides along: a ghost copy fixed to the ghost's end-effector.
      const holder = state.scene.devices.find((d) => d.name === preview.device);
      const box = holder && holder.holding ? this.boxBodies.get(holder.holding) : null;
      const ee = this.rig.bodies.get(`${preview.device}/ee`);
      const ghostEe = entry.ghost.bodies.get(`${preview.device}/ee`);
      if (box && ee && ghostEe) {
        this.world.updateMatrixWorld(true);
        const relative = new THREE.Matrix4().copy(ee.matrixWorld).invert().multiply(box.outer.matrixWorld);
        const copy = new THREE.Group();
        for (const m of box.meshes) {
          const g = new THREE.Mesh(m.geometry, new THREE.MeshStandardMaterial({ color: COLORS.held, transparent: true, opacity: 0.5 }));
          g.position.copy(m.position);
          g.quaternion.copy(m.quaternion);
          copy.add(g);
        }
        relative.decompose(copy.position, copy.quaternion, copy.scale);
        ghostEe.add(copy);
        entry.held = copy;
      }
    } else {
      const times = plan.times && plan.times.length === path.length ? plan.times : path.map((_, i) => i);
      entry.times = times;
      entry.duration = Math.max((times[times.length - 1] || 0) - (times[0] || 0), 1);
      entry.marker = new THREE.Mesh(new THREE.SphereGeometry(0.05, 16, 12), new THREE.MeshBasicMaterial({ color }));
      this.planGroup.add(entry.marker);
    }
    this.plans.push(entry);
  }

  _pose(entry, u) {
    const times = entry.times || [];
    if (!times.length) return;
    const t = times[0] + u * (times[times.length - 1] - times[0]);
    let i = 0;
    while (i < times.length - 2 && times[i + 1] < t) i += 1;
    const j = Math.min(i + 1, times.length - 1);
    const span = Math.max(times[j] - times[i], 1e-6);
    const f = Math.min(Math.max((t - times[i]) / span, 0), 1);
    if (entry.ghost && entry.preview) {
      const a = entry.preview.q[i];
      const b = entry.preview.q[j];
      entry.ghost.setJoints(entry.preview.joint_names, a.map((v, k) => v + (b[k] - v) * f));
    } else if (entry.marker && entry.path.length) {
      const a = entry.path[Math.min(i, entry.path.length - 1)];
      const b = entry.path[Math.min(j, entry.path.length - 1)];
      entry.marker.position.set(a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f);
    }
  }

  // -- immersive view (the paper's VR): WebXR on the same scene ------------------------
  // The cell is z-up; WebXR is y-up with the floor at y = 0: the scene turns about x
  // and stands a little in front of the viewer. The controllers answer the decision:
  // the right trigger approves what is shown, the left trigger says no (cancel the
  // plan, or another plan for a proposal). In the headset the view renders every frame
  // (the headset asks for frames); on screen it renders on change again.
  async xrSupported() {
    try {
      return !!(this.ok && navigator.xr && await navigator.xr.isSessionSupported("immersive-vr"));
    } catch {
      return false;
    }
  }

  async enterXR({ onSelect } = {}) {
    if (!this.ok || this.xrSession) return this.xrSession;
    const session = await navigator.xr.requestSession("immersive-vr", { optionalFeatures: ["local-floor"] });
    this.renderer.xr.enabled = true;
    this.renderer.xr.setReferenceSpaceType("local-floor");
    await this.renderer.xr.setSession(session);
    this.xrSession = session;
    this.scene.rotation.x = -Math.PI / 2;
    this.scene.position.set(0, 0, -1.5);
    this.xrControllers = [0, 1].map((i) => {
      const controller = this.renderer.xr.getController(i);
      controller.addEventListener("connected", (e) => { controller.userData.handedness = e.data && e.data.handedness; });
      controller.addEventListener("select", () => onSelect && onSelect(controller.userData.handedness || (i ? "left" : "right")));
      this.scene.add(controller);
      return controller;
    });
    this.renderer.setAnimationLoop((time) => this._renderXR(time));
    session.addEventListener("end", () => this._leftXR());
    return session;
  }

  async exitXR() {
    if (this.xrSession) await this.xrSession.end();
  }

  _renderXR(time) {
    if (this.playing && this.plans.length) {
      const duration = Math.max(...this.plans.map((p) => p.duration));
      this.u = Math.min((time - this.playStart) / 1000 / duration, 1);
      if (this.u >= 1) this.playing = false;
    }
    for (const plan of this.plans) this._pose(plan, this.u);
    this.xrFrames = (this.xrFrames || 0) + 1;
    this.renderer.render(this.scene, this.camera);
  }

  _leftXR() {
    this.renderer.setAnimationLoop(null);
    for (const c of this.xrControllers || []) this.scene.remove(c);
    this.xrControllers = [];
    this.xrSession = null;
    this.renderer.xr.enabled = false;
    this.scene.rotation.x = 0;
    this.scene.position.set(0, 0, 0);
    if (this.onXREnd) this.onXREnd();
    this._resize();
  }

  scrub(u) {
    this.playing = false;
    this.u = Math.min(Math.max(u, 0), 1);
    this.requestRender();
  }

  replay() {
    if (!this.plans.length) return;
    this.playing = true;
    this.u = 0;
    this.playStart = performance.now();
    this.requestRender();
  }
}
