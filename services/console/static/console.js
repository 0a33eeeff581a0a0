// The kinbot console: draws what the server sends over /ws on the canvas, sends the buttons.
// Map frame: metres, y up; the canvas is scaled to fit the map and flipped.
"use strict";

const canvas = document.getElementById("map");
const ctx2d = canvas.getContext("2d");
const view = {map: null, img: null, pose: null, path: null, paths: [], track: [],
              obstacle: null, nav: null, goal: null, others: {}};
// a fleet's console has a page per robot: ?robot=r2 (the server's first robot without it)
const robotParam = new URLSearchParams(location.search).get("robot");
// read by people and by the browser test; nothing here is used to steer
window.kinbot = {connected: false, robot: "", robots: [], others: 0, mapVersion: -1, mapFrame: null, poses: 0, paths: 0, pathPoints: 0,
                 trackPoints: 0, poseMode: "", navState: "", reason: "", lastAck: null,
                 corridorVertices: 0, blockingPoints: 0, corridorDraws: 0, blockingDraws: 0};
let ws = null;
// ?latency: each pose's [stamp, arrived, drawn]: wall clock ms of its stamp, of its WebSocket
// message and of the animation frame that showed it (make bench)
const latency = new URLSearchParams(location.search).has("latency") ? [] : null;
if (latency) window.kinbot.latency = latency;

function scale() {
  const m = view.map;
  return Math.min(canvas.width / (m.width * m.resolution_m),
                  canvas.height / (m.height * m.resolution_m));
}
function toCanvas(x, y) {
  const m = view.map, s = scale();
  return [(x - m.origin[0]) * s, canvas.height - (y - m.origin[1]) * s];
}
function toMap(px, py) {
  const m = view.map, s = scale();
  return [px / s + m.origin[0], (canvas.height - py) / s + m.origin[1]];
}

function polyline(points, style, width) {
  if (!points || points.length < 2) return;
  ctx2d.strokeStyle = style; ctx2d.lineWidth = width;
  ctx2d.beginPath();
  points.forEach((p, i) => { const [cx, cy] = toCanvas(p[0], p[1]);
                             i ? ctx2d.lineTo(cx, cy) : ctx2d.moveTo(cx, cy); });
  ctx2d.stroke();
}

function draw() {
  ctx2d.clearRect(0, 0, canvas.width, canvas.height);
  if (!view.map || !view.img) return;
  const m = view.map, s = scale();
  ctx2d.imageSmoothingEnabled = false;
  ctx2d.drawImage(view.img, 0, canvas.height - m.height * m.resolution_m * s,
                  m.width * m.resolution_m * s, m.height * m.resolution_m * s);
  view.paths.slice(0, -1).forEach(p => polyline(p, "rgba(255,152,0,0.35)", 1.5));  // re-plans
  polyline(view.path && view.path.waypoints, "#ff9800", 3);
  polyline(view.track, "#1e88e5", 2);
  if (view.nav && view.nav.goal) {
    const [gx, gy] = toCanvas(view.nav.goal[0], view.nav.goal[1]);
    ctx2d.strokeStyle = "#2e7d32"; ctx2d.lineWidth = 3;
    ctx2d.beginPath(); ctx2d.arc(gx, gy, 8, 0, 2 * Math.PI); ctx2d.stroke();
  }
  const ob = view.obstacle;
  if (ob && ob.corridor.length >= 3) {  // the corridor the watch checks: a translucent band
    ctx2d.fillStyle = ob.blocked ? "rgba(213,0,0,0.18)" : "rgba(0,150,136,0.18)";
    ctx2d.beginPath();
    ob.corridor.forEach((q, i) => { const [cx, cy] = toCanvas(q[0], q[1]);
                                    i ? ctx2d.lineTo(cx, cy) : ctx2d.moveTo(cx, cy); });
    ctx2d.closePath(); ctx2d.fill();
    window.kinbot.corridorDraws += 1;
  }
  if (ob && ob.blocking.length) {  // the points in it, red dots
    ctx2d.fillStyle = "#d50000";
    ob.blocking.forEach(q => { const [cx, cy] = toCanvas(q[0], q[1]);
                               ctx2d.beginPath(); ctx2d.arc(cx, cy, 3, 0, 2 * Math.PI); ctx2d.fill(); });
    window.kinbot.blockingDraws += 1;
  }
  if (ob && ob.blocked && ob.at) {  // the obstacle's front on the path
    const [ox, oy] = toCanvas(ob.at[0], ob.at[1]);
    ctx2d.strokeStyle = "#b71c1c"; ctx2d.lineWidth = 2;
    ctx2d.strokeRect(ox - 6, oy - 6, 12, 12);
  }
  Object.entries(view.others).forEach(([name, o]) => {  // the site's other robots, grey
    const [ox, oy] = toCanvas(o.x, o.y), r = 0.3 * s;
    ctx2d.fillStyle = "rgba(97,97,97,0.7)";
    ctx2d.beginPath(); ctx2d.arc(ox, oy, r, 0, 2 * Math.PI); ctx2d.fill();
    ctx2d.strokeStyle = "#fff"; ctx2d.lineWidth = 2;
    ctx2d.beginPath(); ctx2d.moveTo(ox, oy);
    ctx2d.lineTo(ox + r * Math.cos(o.theta), oy - r * Math.sin(o.theta)); ctx2d.stroke();
    ctx2d.fillStyle = "#212121"; ctx2d.font = "12px sans-serif";
    ctx2d.fillText(name, ox + r + 2, oy - r);
  });
  const p = view.pose;
  if (p) {
    const [px, py] = toCanvas(p.x, p.y);
    ctx2d.fillStyle = "rgba(30,136,229,0.2)";  // 2-sigma position
    ctx2d.beginPath(); ctx2d.arc(px, py, Math.max(p.sigma_m * s, 3), 0, 2 * Math.PI); ctx2d.fill();
    ctx2d.fillStyle = "rgba(30,136,229,0.25)";  // 2-sigma heading
    ctx2d.beginPath(); ctx2d.moveTo(px, py);
    ctx2d.arc(px, py, 0.6 * s, -p.theta - p.sigma_theta, -p.theta + p.sigma_theta);
    ctx2d.fill();
    const r = 0.3 * s;  // the robot's radius
    ctx2d.fillStyle = p.converged ? "#0d47a1" : "#9e9e9e";
    ctx2d.beginPath(); ctx2d.arc(px, py, r, 0, 2 * Math.PI); ctx2d.fill();
    ctx2d.strokeStyle = "#fff"; ctx2d.lineWidth = 2;
    ctx2d.beginPath(); ctx2d.moveTo(px, py);
    ctx2d.lineTo(px + r * Math.cos(p.theta), py - r * Math.sin(p.theta)); ctx2d.stroke();
  }
}

function text(id, s) { document.getElementById(id).textContent = s; }

function robotLinks(robots, current) {
  const nav = document.getElementById("robots");
  nav.replaceChildren(...(robots.length > 1 ? robots : []).map(r => {
    const a = document.createElement("a");
    a.textContent = r; a.href = "?robot=" + encodeURIComponent(r);
    if (r === current) a.className = "current";
    return a;
  }));
}

function apply(u) {
  if (u.robot) {
    window.kinbot.robot = u.robot; window.kinbot.robots = u.robots;
    document.title = `kinbot ${u.robot}`;
    text("robot", u.robot);
    robotLinks(u.robots, u.robot);
  }
  if (u.others) { view.others = u.others; window.kinbot.others = Object.keys(u.others).length; }
  if (u.map) {
    view.map = u.map;
    const img = new Image();
    img.onload = () => { view.img = img; draw(); };
    img.src = u.map.png;
    window.kinbot.mapVersion = u.map.version;
    window.kinbot.mapFrame = {origin: u.map.origin, resolution_m: u.map.resolution_m,
                              width: u.map.width, height: u.map.height};
  }
  if (u.pose) {
    view.pose = u.pose; window.kinbot.poses += 1; window.kinbot.poseMode = u.pose.mode;
    const p = u.pose;
    if (latency) {
      const arrived = performance.timeOrigin + performance.now();
      requestAnimationFrame(() => latency.push([p.stamp_ms, arrived, performance.timeOrigin + performance.now()]));
    }
    text("pose", `x ${p.x.toFixed(2)} m  y ${p.y.toFixed(2)} m  θ ${(p.theta * 180 / Math.PI).toFixed(1)}°\n` +
                 `±${p.sigma_m.toFixed(2)} m ±${(p.sigma_theta * 180 / Math.PI).toFixed(1)}°  ${p.mode}` +
                 (p.converged ? "" : " (not converged)"));
  }
  if (u.path) {
    view.path = u.path; window.kinbot.paths += 1;
    window.kinbot.pathPoints = u.path.waypoints.length;
    if (u.path.waypoints.length) { view.paths.push(u.path.waypoints); view.paths = view.paths.slice(-6); }
    text("path", `${u.path.status} ${u.path.length_m} m, ${u.path.waypoints.length} points` +
                 ` (goal ${u.path.goal_id}, map v${u.path.map_version})` +
                 (u.path.message ? "\n" + u.path.message : ""));
  }
  if (u.track_add) {
    view.track = view.track.concat(u.track_add).slice(-2000);
    window.kinbot.trackPoints = view.track.length;
  }
  if (u.obstacle) {
    view.obstacle = u.obstacle;
    const o = u.obstacle;
    window.kinbot.corridorVertices = o.corridor.length;
    window.kinbot.blockingPoints = o.blocking.length;
    text("obstacle", o.blocked ? `${o.state}: ${o.points} points at ${o.distance_m} m along the path` +
                                 (o.reason ? `\n${o.reason}` : "") : o.state);
  }
  if (u.nav) {
    view.nav = u.nav;
    window.kinbot.navState = u.nav.state; window.kinbot.reason = u.nav.reason;
    text("nav", `nav: ${u.nav.state}` + (u.nav.segments ? ` (segment ${u.nav.segment}/${u.nav.segments},` +
                ` ${Math.round(u.nav.progress * 100)} %)` : ""));
    text("reason", u.nav.reason);
  }
  if (u.health) {
    const body = document.querySelector("#health tbody");
    body.replaceChildren(...u.health.map(h => {
      const tr = document.createElement("tr");
      tr.className = h.alive ? "" : "down";
      [h.service, h.alive ? "ready" : "down", h.waiting_for ? "waiting for " + h.waiting_for : "",
       `up ${Math.round(h.uptime_s)} s`, h.errors ? `${h.errors} errors` : ""].forEach(c => {
        const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); });
      return tr;
    }));
  }
  if (u.ack) {
    window.kinbot.lastAck = u.ack;
    text("ack", u.ack.ok ? "sent: " + u.ack.done : "refused: " + u.ack.error);
  }
  draw();
}

function send(cmd) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(cmd));
  else text("ack", "not connected");
}

function connect() {
  const q = robotParam ? "?robot=" + encodeURIComponent(robotParam) : "";
  ws = new WebSocket(`ws://${location.host}/ws${q}`);
  ws.onopen = () => { window.kinbot.connected = true; text("link", "live");
                      document.getElementById("link").className = "good"; };
  ws.onmessage = ev => apply(JSON.parse(ev.data));
  ws.onclose = () => {
    window.kinbot.connected = false; text("link", "disconnected, retrying");
    document.getElementById("link").className = "bad";
    setTimeout(connect, 1000);
  };
}

canvas.addEventListener("click", ev => {
  if (!view.map) return;
  const r = canvas.getBoundingClientRect();
  const [x, y] = toMap((ev.clientX - r.left) * canvas.width / r.width,
                       (ev.clientY - r.top) * canvas.height / r.height);
  if (confirm(`Drive to (${x.toFixed(2)}, ${y.toFixed(2)})?`)) send({cmd: "goal", x, y});
});
document.getElementById("pause").onclick = () => send({cmd: "pause"});
document.getElementById("resume").onclick = () => send({cmd: "resume"});
document.getElementById("localise").onclick = () => {
  if (confirm("Forget the pose and localise again over the whole map?")) send({cmd: "localise"});
};
connect();
