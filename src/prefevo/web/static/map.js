// The top-down map: barrier, light, start, the path walked so far and the T/2 point.

/** World bounds holding the scene and every given replay's torso path, with a margin. */
export function mapBounds(scene, replays) {
  const xs = [scene.start[0], scene.target[0], scene.edge_point[0]];
  const ys = [scene.start[1], scene.target[1], scene.edge_point[1]];
  const boxes = [...scene.obstacles];
  for (const replay of replays) if (replay && replay.obstacles) boxes.push(...replay.obstacles);
  for (const box of boxes) {
    xs.push(box.center[0] - box.half_size[0], box.center[0] + box.half_size[0]);
    ys.push(box.center[1] - box.half_size[1], box.center[1] + box.half_size[1]);
  }
  for (const replay of replays) {
    if (!replay) continue;
    for (const pose of replay.poses) {
      xs.push(pose[0]);
      ys.push(pose[1]);
    }
  }
  const margin = 0.8;
  return {
    x0: Math.min(...xs) - margin,
    x1: Math.max(...xs) + margin,
    y0: Math.min(...ys) - margin,
    y1: Math.max(...ys) + margin,
  };
}

export function drawMap(canvas, scene, replay, t, bounds) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width;
  const h = canvas.height;
  const scale = Math.min(w / (bounds.x1 - bounds.x0), h / (bounds.y1 - bounds.y0));
  const ox = (w - scale * (bounds.x1 - bounds.x0)) / 2;
  const oy = (h - scale * (bounds.y1 - bounds.y0)) / 2;
  const px = (x) => ox + (x - bounds.x0) * scale;
  const py = (y) => h - oy - (y - bounds.y0) * scale; // +y points up the map
  ctx.clearRect(0, 0, w, h);
  ctx.fillStyle = "#eef0ea";
  ctx.fillRect(0, 0, w, h);
  ctx.strokeStyle = "#dde1d8";
  ctx.lineWidth = 1;
  for (let x = Math.ceil(bounds.x0); x <= bounds.x1; x++) {
    ctx.beginPath(); ctx.moveTo(px(x), 0); ctx.lineTo(px(x), h); ctx.stroke();
  }
  for (let y = Math.ceil(bounds.y0); y <= bounds.y1; y++) {
    ctx.beginPath(); ctx.moveTo(0, py(y)); ctx.lineTo(w, py(y)); ctx.stroke();
  }
  ctx.fillStyle = "#8c8c99";
  // a world that places its obstacles at each start: the barrier this walk met
  for (const box of (replay && replay.obstacles) || scene.obstacles) {
    const [cx, cy] = box.center;
    const [hx, hy] = box.half_size;
    ctx.fillRect(px(cx - hx), py(cy + hy), 2 * hx * scale, 2 * hy * scale);
  }
  ctx.fillStyle = "#ffffff";
  ctx.strokeStyle = "#7a807a";
  ctx.beginPath(); ctx.arc(px(scene.start[0]), py(scene.start[1]), 5, 0, 2 * Math.PI);
  ctx.fill(); ctx.stroke();
  ctx.fillStyle = "#f2cf00";
  ctx.beginPath(); ctx.arc(px(scene.target[0]), py(scene.target[1]), 7, 0, 2 * Math.PI);
  ctx.fill(); ctx.stroke();
  if (!replay) return;
  const poses = replay.poses;
  const last = replay.frames - 1;
  const now = Math.max(0, Math.min(last, t));
  // the whole path, faint; the part walked so far, strong
  ctx.lineJoin = "round";
  ctx.strokeStyle = "rgba(51, 102, 204, 0.25)";
  ctx.lineWidth = 2;
  ctx.beginPath();
  poses.forEach((p, i) => (i ? ctx.lineTo(px(p[0]), py(p[1])) : ctx.moveTo(px(p[0]), py(p[1]))));
  ctx.stroke();
  ctx.strokeStyle = "#3366cc";
  ctx.lineWidth = 3;
  ctx.beginPath();
  for (let i = 0; i <= Math.floor(now); i++) {
    const p = poses[i];
    if (i) ctx.lineTo(px(p[0]), py(p[1])); else ctx.moveTo(px(p[0]), py(p[1]));
  }
  ctx.stroke();
  // T/2: where eq. 6 reads the robot
  const half = poses[replay.half_frame];
  const reached = now >= replay.half_frame;
  ctx.save();
  ctx.translate(px(half[0]), py(half[1]));
  ctx.rotate(Math.PI / 4);
  ctx.fillStyle = reached ? "#e8730c" : "rgba(232, 115, 12, 0.35)";
  ctx.strokeStyle = "#8a4307";
  ctx.fillRect(-6, -6, 12, 12);
  ctx.strokeRect(-6, -6, 12, 12);
  ctx.restore();
  ctx.fillStyle = "#8a4307";
  ctx.font = "12px system-ui, sans-serif";
  ctx.fillText("T/2", px(half[0]) + 10, py(half[1]) - 8);
  // the robot now: its torso, turned as it is (heading from the quaternion)
  const i = Math.floor(now);
  const p = poses[i];
  const [qw, qx, qy, qz] = [p[3], p[4], p[5], p[6]];
  const yaw = Math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz));
  const size = Math.max(6, 0.7 * scale);
  ctx.save();
  ctx.translate(px(p[0]), py(p[1]));
  ctx.rotate(-yaw);
  ctx.fillStyle = "#3366cc";
  ctx.fillRect(-size / 2, -size / 2, size, size);
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(-size / 4, -size / 2, size / 2, size / 6); // its front
  ctx.restore();
}

/** The small chart of the best distance to the light, generation by generation. */
export function drawChart(canvas, history) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width;
  const h = canvas.height;
  ctx.clearRect(0, 0, w, h);
  ctx.fillStyle = "#f7f8f6";
  ctx.fillRect(0, 0, w, h);
  ctx.fillStyle = "#5b6670";
  ctx.font = "11px system-ui, sans-serif";
  if (!history.length) {
    ctx.fillText("no generation yet", 10, h / 2);
    return;
  }
  const left = 34, right = 8, top = 10, bottom = 20;
  const values = history.map((r) => r[1]);
  const lo = Math.min(0, ...values);
  const hi = Math.max(...values) * 1.05 || 1;
  const g0 = history[0][0];
  const g1 = Math.max(g0 + 1, history[history.length - 1][0]);
  const x = (g) => left + ((g - g0) / (g1 - g0)) * (w - left - right);
  const y = (v) => top + (1 - (v - lo) / (hi - lo)) * (h - top - bottom);
  ctx.strokeStyle = "#c9ced3";
  ctx.beginPath(); ctx.moveTo(left, top); ctx.lineTo(left, h - bottom); ctx.lineTo(w - right, h - bottom);
  ctx.stroke();
  ctx.fillText(hi.toFixed(1), 2, top + 8);
  ctx.fillText(lo.toFixed(1), 2, h - bottom);
  ctx.fillText(`generation ${g1}`, w - right - 80, h - 5);
  // best in the population each generation (faint) and best so far (strong)
  ctx.strokeStyle = "rgba(47, 95, 179, 0.35)";
  ctx.beginPath();
  history.forEach(([g, v], i) => (i ? ctx.lineTo(x(g), y(v)) : ctx.moveTo(x(g), y(v))));
  ctx.stroke();
  ctx.strokeStyle = "#2f5fb3";
  ctx.lineWidth = 2;
  ctx.beginPath();
  let best = Infinity;
  history.forEach(([g, v], i) => {
    best = Math.min(best, v);
    if (i) ctx.lineTo(x(g), y(best)); else ctx.moveTo(x(g), y(best));
  });
  ctx.stroke();
  ctx.lineWidth = 1;
}
