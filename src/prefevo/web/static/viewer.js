// The 3D replay of one robot's evaluation (three.js, shipped in ./vendor).
// World axes are MuJoCo's: z up, the barrier across y = 3, the light at the target.
import * as THREE from "./vendor/three.module.min.js";

THREE.Object3D.DEFAULT_UP.set(0, 0, 1);

const TORSO_COLOR = 0x3366cc;
const BODIES = 5; // torso, front_left, front_right, back_right, back_left
const POSE = 7; // x, y, z, qw, qx, qy, qz

export class RobotView {
  constructor(container, scene) {
    this.container = container;
    this.replay = null;
    this.renderedFrames = 0;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    container.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xcfe0ee);
    this.camera = new THREE.PerspectiveCamera(45, 16 / 10, 0.05, 200);
    this._buildWorld(scene);
    this._buildRobot(scene.robot);
    this._resize();
    new ResizeObserver(() => this._resize()).observe(container);
  }

  _buildWorld(scene) {
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x667766, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(-4, -6, 10);
    this.scene.add(sun);
    const floor = new THREE.Mesh(
      new THREE.PlaneGeometry(60, 60),
      new THREE.MeshLambertMaterial({ color: 0xcdd8cd }),
    );
    this.scene.add(floor);
    const grid = new THREE.GridHelper(60, 60, 0xa9b5a9, 0xb9c4b9);
    grid.rotation.x = Math.PI / 2; // GridHelper lies in x-z; the floor is x-y
    grid.position.z = 0.002;
    this.scene.add(grid);
    const wall = new THREE.MeshLambertMaterial({ color: 0x8c8c99 });
    this.sceneObstacles = scene.obstacles;
    this.walls = [];
    for (const box of scene.obstacles) {
      const [hx, hy, hz] = box.half_size;
      const mesh = new THREE.Mesh(new THREE.BoxGeometry(2 * hx, 2 * hy, 2 * hz), wall);
      mesh.position.set(box.center[0], box.center[1], hz);
      this.scene.add(mesh);
      this.walls.push(mesh);
    }
    const light = new THREE.Mesh(
      new THREE.SphereGeometry(0.15, 24, 16),
      new THREE.MeshBasicMaterial({ color: 0xffe23a }),
    );
    light.position.set(scene.target[0], scene.target[1], 0.15);
    this.scene.add(light);
    const glow = new THREE.PointLight(0xffe23a, 3, 4);
    glow.position.copy(light.position);
    this.scene.add(glow);
    const start = new THREE.Mesh(
      new THREE.CircleGeometry(0.18, 24),
      new THREE.MeshBasicMaterial({ color: 0xffffff }),
    );
    start.position.set(scene.start[0], scene.start[1], 0.004);
    this.scene.add(start);
    // where the robot was at T/2 (eq. 6 reads it there): shown once the replay has one
    this.halfMarker = new THREE.Mesh(
      new THREE.RingGeometry(0.25, 0.34, 32),
      new THREE.MeshBasicMaterial({ color: 0xe8730c, side: THREE.DoubleSide }),
    );
    this.halfMarker.position.z = 0.006;
    this.halfMarker.visible = false;
    this.scene.add(this.halfMarker);
  }

  _buildRobot(robot) {
    const [hx, hy, hz] = robot.torso_half;
    this.bodies = [];
    const torso = new THREE.Mesh(
      new THREE.BoxGeometry(2 * hx, 2 * hy, 2 * hz),
      new THREE.MeshLambertMaterial({ color: TORSO_COLOR }),
    );
    // a stripe on the front edge shows which way the robot faces (+y in its frame)
    const nose = new THREE.Mesh(
      new THREE.BoxGeometry(2 * hx * 0.6, 0.06, 2 * hz + 0.01),
      new THREE.MeshLambertMaterial({ color: 0xf2f2f2 }),
    );
    nose.position.set(0, hy - 0.03, 0);
    torso.add(nose);
    this.scene.add(torso);
    this.bodies.push(torso);
    const legMaterial = new THREE.MeshLambertMaterial({ color: 0x40464d });
    const footMaterial = new THREE.MeshLambertMaterial({ color: 0xe6662e });
    const length = robot.leg_length;
    for (let i = 0; i < 4; i++) {
      const leg = new THREE.Group();
      const capsule = new THREE.Mesh(
        new THREE.CapsuleGeometry(robot.leg_radius, length, 4, 12),
        legMaterial,
      );
      capsule.rotation.x = Math.PI / 2; // the capsule's axis is y; the leg hangs along -z
      capsule.position.z = -length / 2;
      leg.add(capsule);
      const foot = new THREE.Mesh(new THREE.SphereGeometry(robot.foot_radius, 16, 12), footMaterial);
      foot.position.z = -length;
      leg.add(foot);
      this.scene.add(leg);
      this.bodies.push(leg);
    }
    // rangefinders: a line from the torso's side along each ray, as long as the ray
    // reaches (to the obstacle it reads, red, or to its range, faint)
    this.rays = [];
    this.rayRange = robot.rangefinder_range || 0;
    for (const ray of robot.rangefinders || []) {
      const geometry = new THREE.BufferGeometry();
      geometry.setAttribute("position", new THREE.Float32BufferAttribute(new Float32Array(6), 3));
      const material = new THREE.LineBasicMaterial({ color: 0xbbbbbb, transparent: true });
      const line = new THREE.Line(geometry, material);
      line.userData = ray;
      torso.add(line);
      this.rays.push(line);
      this._setRay(line, 0);
    }
    for (const body of this.bodies) body.visible = false; // until a replay is given
    this._qa = new THREE.Quaternion();
    this._qb = new THREE.Quaternion();
    this._camTarget = new THREE.Vector3();
  }

  /** Draw one ray for its reading (0: nothing within range; 1: contact). */
  _setRay(line, reading) {
    const { from, direction } = line.userData;
    const length = reading > 0 ? (1 - reading) * this.rayRange : this.rayRange;
    const position = line.geometry.attributes.position;
    position.setXYZ(0, from[0], from[1], from[2]);
    position.setXYZ(1, from[0] + direction[0] * length, from[1] + direction[1] * length, from[2]);
    position.needsUpdate = true;
    line.material.color.setHex(reading > 0 ? 0xd62828 : 0xbbbbbb);
    line.material.opacity = reading > 0 ? 1.0 : 0.5;
  }

  _resize() {
    const width = this.container.clientWidth || 400;
    const height = this.container.clientHeight || 300;
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  setReplay(replay) {
    this.replay = replay;
    // a world that places its obstacles at each start: the barrier this walk met
    const boxes = replay.obstacles || this.sceneObstacles;
    boxes.forEach((box, k) => this.walls[k].position.set(box.center[0], box.center[1], box.half_size[2]));
    const half = replay.poses[replay.half_frame];
    this.halfMarker.position.x = half[0];
    this.halfMarker.position.y = half[1];
    this.halfMarker.visible = true;
    for (const body of this.bodies) body.visible = true;
  }

  /** Pose the robot at a fractional frame (poses are interpolated between frames). */
  show(t) {
    const replay = this.replay;
    if (!replay) return;
    const last = replay.frames - 1;
    const clamped = Math.max(0, Math.min(last, t));
    const i = Math.floor(clamped);
    const j = Math.min(last, i + 1);
    const f = clamped - i;
    const a = replay.poses[i];
    const b = replay.poses[j];
    for (let body = 0; body < BODIES; body++) {
      const o = body * POSE;
      const mesh = this.bodies[body];
      mesh.position.set(
        a[o] + (b[o] - a[o]) * f,
        a[o + 1] + (b[o + 1] - a[o + 1]) * f,
        a[o + 2] + (b[o + 2] - a[o + 2]) * f,
      );
      // MuJoCo quaternions are (w, x, y, z); three.js takes (x, y, z, w)
      this._qa.set(a[o + 4], a[o + 5], a[o + 6], a[o + 3]);
      this._qb.set(b[o + 4], b[o + 5], b[o + 6], b[o + 3]);
      mesh.quaternion.slerpQuaternions(this._qa, this._qb, f);
    }
    if (replay.ranges) {
      const readings = replay.ranges[f < 0.5 ? i : j];
      this.rays.forEach((line, k) => this._setRay(line, readings[k]));
    }
    const torso = this.bodies[0].position;
    this._camTarget.set(torso.x, torso.y, 0.2);
    this.camera.position.set(torso.x - 2.2, torso.y - 3.6, 2.6);
    this.camera.lookAt(this._camTarget);
    this.render();
  }

  render() {
    this.renderer.render(this.scene, this.camera);
    this.renderedFrames += 1;
  }

  /** Where each obstacle is drawn now, [x, y] (for tests: the walk's own barrier?). */
  wallCentres() {
    return this.walls.map((mesh) => [mesh.position.x, mesh.position.y]);
  }

  /** Pixels of the torso's blue in the last frame drawn (for tests: did a robot render?). */
  robotPixels() {
    const source = this.renderer.domElement;
    const probe = document.createElement("canvas");
    probe.width = source.width;
    probe.height = source.height;
    const context = probe.getContext("2d");
    context.drawImage(source, 0, 0);
    const data = context.getImageData(0, 0, probe.width, probe.height).data;
    let count = 0;
    for (let p = 0; p < data.length; p += 4) {
      const r = data[p], g = data[p + 1], b = data[p + 2];
      if (b > r + 60 && b > g + 25) count += 1;
    }
    return count;
  }
}
