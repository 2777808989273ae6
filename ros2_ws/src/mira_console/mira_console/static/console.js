// The console page: one WebSocket for state and commands, the camera as a JPEG fetched when a
// new frame is announced. No build step, no libraries.
"use strict";
const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token") || "";
const withToken = (path) => token ? `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : path;
let socket = null;
let nextId = 1;
let cameraSeq = -1;
let shownResult = null;  // re-rendered only when it changes: its pictures load once
let renderSeq = 0;
let renderId = 0;  // the render shown: a click names it

// A panel is rewritten only when its content changed: rebuilding the same HTML at the state
// rate costs the browser a layout and a paint each time, for every page open.
const shownHtml = new WeakMap();
function setHtml(element, html) {
  if (shownHtml.get(element) === html) return false;
  shownHtml.set(element, html);
  element.innerHTML = html;
  return true;
}

function setText(element, text) {
  if (element.textContent !== text) element.textContent = text;
}

function showError(text) {
  const box = $("error");
  box.textContent = text;
  box.hidden = !text;
}

function send(cmd, fields = {}) {
  if (!socket || socket.readyState !== WebSocket.OPEN) {
    showError(`${cmd}: not connected to the console`);
    return;
  }
  socket.send(JSON.stringify({ cmd, id: nextId++, ...fields }));
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  socket = new WebSocket(withToken(`${scheme}://${location.host}/ws`));
  socket.onopen = () => {
    $("link").textContent = "connected"; $("link").className = "badge ok"; showError("");
    send("teach_dataset", { dataset: $("teach-dataset").value });
  };
  socket.onclose = () => {
    $("link").textContent = "disconnected"; $("link").className = "badge bad";
    showError("Connection to the console lost; reconnecting...");
    setTimeout(connect, 1000);
  };
  socket.onmessage = (event) => {
    const message = JSON.parse(event.data);
    if (message.type === "state") render(message);
    else if (message.type === "reply") {
      if (!message.success) showError(`${message.cmd || "command"}: ${message.message}`);
      else showError("");
    }
  };
}

const fmt = (v, digits = 1) => (v === null || v === undefined) ? "-" : Number(v).toFixed(digits);

function render(state) {
  setHtml($("nodes"), Object.entries(state.nodes).map(([name, alive]) =>
    `<tr><td>${name}</td><td><span class="badge ${alive ? "ok" : "bad"}" data-node="${name}">${alive ? "alive" : "missing"}</span></td></tr>`).join(""));
  const j = state.joints;
  if (j && j.names) {
    setHtml($("joints"), j.names.map((n, i) =>
      `<tr><td>${n}</td><td class="joint" data-joint="${n}">${fmt(j.positions[i] * 180 / Math.PI, 2)}&deg;</td><td class="muted">${fmt(j.velocities[i], 3)} rad/s</td></tr>`).join(""));
    setText($("joints-age"), `${fmt(j.age_s * 1000, 0)} ms ago`);
  }
  const g = state.grasped;
  setText($("grasp"), g && g.value !== undefined ? (g.value ? "holding a part" : "empty") : "unknown");
  const robot = state.robot;
  const program = robot.program_running === null ? "program not reported" : (robot.program_running ? "program running" : "program stopped");
  setText($("robot"), `${robot.safety_mode ?? "safety not reported"}, ${program}, speed ${fmt(robot.speed_scaling_percent, 0)} %`);
  $("robot").className = robot.stopped ? "badge bad" : "";
  $("recover").hidden = !robot.stopped;
  if (state.camera.seq !== cameraSeq && state.camera.age_s !== null) {
    cameraSeq = state.camera.seq;
    $("camera").src = withToken(`/camera.jpg?seq=${cameraSeq}`);
  }
  setText($("camera-age"), state.camera.age_s === null ? "no frame yet" : `frame ${fmt(state.camera.age_s, 1)} s old`);
  $("sim-tools").hidden = !state.sim;
  modelFiles = state.model_files || [];
  showModels(state.models);
  const c = state.cycle;
  $("kit").disabled = !!c.running;
  setText($("stage"), c.running ? c.stage : (c.last_id ? (c.success ? "done: success" : "done: failed") : "idle"));
  setText($("detail"), c.running ? (c.detail || "") : "");
  $("progress").value = c.running ? (c.progress || 0) : (c.last_id ? 1 : 0);
  if (!c.running && c.last_id && c.last_id !== shownResult) {
    shownResult = c.last_id;
    $("result").innerHTML = `<p>${c.success ? "Success" : "Failed"}${c.failure_reason ? ` [${c.failure_reason}]` : ""}: ${escapeHtml(c.message || "")}</p>`
      + `<p class="muted">capture ${fmt(c.capture_s)} s, fit ${fmt(c.fit_s)} s (${c.fit_iterations ?? "-"} it, ${fmt(c.fit_psnr_db)} dB), policy ${fmt(c.policy_s)} s, motion ${fmt(c.motion_s)} s, total ${fmt(c.total_s)} s</p>`
      + answerPictures(c);
  }
  const r = state.render;
  if (r && r.seq && r.seq !== renderSeq) {
    renderSeq = r.seq;
    renderId = r.id;
    for (const kind of ["rgb", "depth"]) {
      const img = $(`render-${kind}`);
      img.src = withToken(`/render/${kind}.png?seq=${r.seq}`);
      img.hidden = false;
    }
    $("render-info").textContent = `scene ${r.scene_id}, roll ${r.roll_deg} deg, pitch ${r.pitch_deg} deg`;
  }
  showTeach(state.teach);
  showFit(state);
  showThumbnails(state.scene);
  setHtml($("history"), state.history.length === 0 ? "<tr><td>none yet</td></tr>" :
    "<tr><th></th><th>ended</th><th>outcome</th><th>total</th><th>operator</th></tr>" + state.history.map((h) =>
      `<tr><td>${(h.pictures || []).includes("pick_value") ? `<img class="thumb" src="${withToken(`/cycles/${h.id}/pick_value.png`)}" alt="pick">` : ""}</td>`
      + `<td>${new Date(h.ended_at_s * 1000).toLocaleTimeString()}</td>`
      + `<td>${h.success ? "success" : (h.failure_reason || "failed")}${h.dry_run ? " (dry run)" : ""}${h.task ? ` [${escapeHtml(h.task)}]` : ""}</td>`
      + `<td>${fmt(h.total_s ?? h.wall_s)} s</td>`
      + `<td>${h.operator_seated === undefined ? "" : (h.operator_seated ? "seated" : "not seated")}`
      + ` <button data-mark="${h.id}" data-seated="true">seated</button><button data-mark="${h.id}" data-seated="false">not</button></td></tr>`).join(""));
}

const PICTURE_LABELS = {
  pick_view: "pick: chosen view", pick_value: "pick: action values",
  place_view: "place: chosen view", place_value: "place: action values",
};

function answerPictures(c) {
  const names = c.pictures || [];
  if (names.length === 0) return "";
  const score = { pick_view: c.pick_score, place_view: c.place_score };
  const view = { pick_view: c.pick_view_index, place_view: c.place_view_index };
  return `<div class="answers">` + names.map((name) =>
    `<figure><img class="answer" data-picture="${name}" src="${withToken(`/cycles/${c.id}/${name}.png`)}" alt="${PICTURE_LABELS[name]}">`
    + `<figcaption>${PICTURE_LABELS[name]}${view[name] !== undefined ? ` (view ${view[name]}, score ${fmt(score[name], 3)})` : ""}</figcaption></figure>`).join("")
    + `</div>`;
}

function escapeHtml(text) {
  return text.replace(/[&<>"]/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[ch]));
}

$("stop").onclick = () => send("stop");
$("recover").onclick = () => send("recover");
function showModels(served) {
  if (!served) { showModelFiles(null); return; }
  const tasks = Object.keys(served.models).sort();
  setText($("models"), tasks.map((t) => {
    const m = served.models[t];
    const what = m.error ? `no model (${m.error})` : `step ${m.step}, ${m.sha256}, ${m.projection}`;
    return `${t}${t === served.default_task ? " (default)" : ""}: ${what}`;
  }).join("; "));
  showModelFiles(served);
  const select = $("kit-task");
  const offered = Array.from(select.options).map((o) => o.value).slice(1);
  if (offered.join() !== tasks.join()) {  // the served tasks changed: offer them, keep the choice if still there
    const chosen = select.value;
    select.replaceChildren(new Option("default", ""), ...tasks.map((t) => new Option(t, t)));
    select.value = tasks.includes(chosen) ? chosen : "";
  }
}

let modelFiles = [];

function showModelFiles(served) {
  const rows = modelFiles.map((m, i) => {
    const current = served && served.models[m.task] && served.models[m.task].sha256 === m.sha256;
    const card = `<a class="card" href="${withToken(`/model-card/${encodeURIComponent(m.sha256)}`)}" target="_blank">card</a>`;
    const [task, name] = [escapeHtml(m.task), escapeHtml(m.name)];
    return `<tr data-model="${name}"><td>${task}</td><td>${name}</td><td class="muted">${escapeHtml(m.sha256)}</td>`
      + `<td>${escapeHtml(m.recipe || "")}</td><td>${current ? "<b>served</b>" : `<button data-serve="${i}">Serve</button>`}</td>`
      + `<td>${m.has_card ? card : ""}</td></tr>`;
  }).join("") || "<tr><td>none found</td></tr>";
  if (!setHtml($("model-files"), rows)) return;  // unchanged: keep the buttons the operator may be pressing
  for (const button of $("model-files").querySelectorAll("button[data-serve]")) {
    const m = modelFiles[Number(button.dataset.serve)];
    button.onclick = () => send("serve_model", { task: m.task, checkpoint: m.path });
  }
}

$("kit").onclick = () => send("kit", { dry_run: $("dry-run").checked, task: $("kit-task").value });
$("reset").onclick = () => send("reset_task", {
  task: $("task").value, seed: parseInt($("seed").value, 10), distribution: $("distribution").value,
});
for (const axis of ["roll", "pitch"]) {
  $(axis).oninput = () => { $(`${axis}-value`).textContent = $(axis).value; };
}
$("render").onclick = () => send("render", {
  roll_deg: parseFloat($("roll").value), pitch_deg: parseFloat($("pitch").value),
});
// -- Scene: the fit's PSNR curve and the captured images ---------------------------------------
let curveKey = "";
let thumbnailSeq = 0;

function showFit(state) {
  // The fit running now (a cycle's or a teaching scene's), else the shown scene's.
  const teach = state.teach ? state.teach.status : {};
  let curve = state.scene.psnr_curve || [], what = state.scene.scene_id ? `${state.scene.scene_id}` : "";
  if (state.cycle.running && state.cycle.psnr_curve) { curve = state.cycle.psnr_curve; what = "fitting (kit cycle)"; }
  else if (teach.running && teach.psnr_curve) { curve = teach.psnr_curve; what = "fitting (teaching scene)"; }
  const key = `${what}:${curve.length}`;
  if (key === curveKey) return;
  curveKey = key;
  const svg = $("psnr-curve");
  if (curve.length === 0) { svg.innerHTML = ""; $("psnr-info").textContent = "no fit yet"; return; }
  const [w, h, pad] = [320, 120, 24];
  const maxIt = Math.max(...curve.map((p) => p[0]), 1);
  const psnr = curve.map((p) => p[1]);
  const lo = Math.floor(Math.min(...psnr)), hi = Math.ceil(Math.max(...psnr, lo + 1));
  const x = (it) => pad + (w - pad - 4) * it / maxIt;
  const y = (db) => h - pad + 4 - (h - pad) * (db - lo) / (hi - lo);
  svg.innerHTML = `<polyline points="${curve.map((p) => `${x(p[0]).toFixed(1)},${y(p[1]).toFixed(1)}`).join(" ")}"/>`
    + `<text x="2" y="${y(hi) + 8}">${hi} dB</text><text x="2" y="${y(lo)}">${lo} dB</text>`
    + `<text x="${w - 60}" y="${h - 4}">${maxIt} it</text>`;
  const last = curve[curve.length - 1];
  $("psnr-info").textContent = `${what}: iteration ${last[0]}, training PSNR ${last[1].toFixed(1)} dB`;
}

function showThumbnails(scene) {
  if (!scene || !scene.seq || scene.seq === thumbnailSeq) return;
  thumbnailSeq = scene.seq;
  $("thumbnails").innerHTML = Array.from({ length: scene.thumbnails }, (_, i) => {
    const at = scene.camera_mm[i] ? `camera at ${scene.camera_mm[i].join(", ")} mm` : "";
    return `<img data-thumbnail="${i}" src="${withToken(`/scene/thumbnail/${i}.jpg?seq=${scene.seq}`)}" title="view ${i + 1}: ${at}" alt="captured view ${i + 1}">`;
  }).join("");
}

// -- Teach -------------------------------------------------------------------------------------
let teachScene = "";

function showTeach(t) {
  if (!t) return;
  teachScene = t.scene_id;
  setText($("teach-scene-id"), t.scene_id ? `teaching on ${t.scene_id}` : "no scene being taught");
  $("render-rgb").classList.toggle("clickable", !!t.scene_id);
  const st = t.status;
  setText($("teach-status"), st.running ? `${st.activity}${st.stage ? `: ${st.stage}` : ""}`
    : (st.activity ? `${st.activity} ${st.success ? "done" : "failed"}` : "idle"));
  setText($("teach-detail"), st.running ? (st.detail || "") : (st.message || ""));
  $("teach-progress").value = st.running ? (st.progress || 0) : (st.activity ? 1 : 0);
  for (const id of ["teach-scene", "teach-try", "teach-save"]) $(id).disabled = !!st.running;
  if (t.scene_id) $("teach-scene").disabled = true;  // one scene at a time: save or abandon it first
  const kinds = Object.keys(t.poses);
  setHtml($("teach-poses"), kinds.length === 0 ? "<tr><td>no pick or place chosen yet</td></tr>" :
    "<tr><th></th><th>tip (mm, base_link)</th><th>tool z</th><th>from</th><th>pixel</th><th>rotation</th></tr>"
    + ["pick", "place"].filter((k) => t.poses[k]).map((k) => {
      const p = t.poses[k];
      const from = p.view ? `view roll ${p.view[0]}, pitch ${p.view[1]}&deg;` : "the arm (freedrive)";
      return `<tr data-pose="${k}"><td>${k}</td><td class="xyz">${p.xyz_mm.map((x) => x.toFixed(1)).join(", ")}</td>`
        + `<td>${p.tool_z.join(", ")}</td><td>${from}</td>`
        + `<td>${p.pixel ? p.pixel.join(", ") : "-"}</td><td>${p.view ? `${p.angle_deg}&deg;` : "-"}</td></tr>`;
    }).join(""));
  setHtml($("teach-episodes"), t.episodes.length === 0 ? "<tr><td>none yet</td></tr>" :
    "<tr><th>episode</th><th>task</th><th>taught by</th><th>at</th><th>how</th><th></th></tr>" + t.episodes.map((e) =>
      `<tr data-episode="${escapeHtml(e.name)}"><td>${escapeHtml(e.name)}</td><td>${escapeHtml(e.task)}</td>`
      + `<td>${escapeHtml(e.by)}</td><td>${escapeHtml(e.at)}</td><td>${escapeHtml(e.method)}</td>`
      + `<td><button data-delete="${escapeHtml(e.name)}">Delete</button></td></tr>`).join(""));
}

const teachFields = () => ({ task: $("teach-task").value, dataset: $("teach-dataset").value, taught_by: $("teach-by").value });
$("teach-dataset").onchange = () => send("teach_dataset", { dataset: $("teach-dataset").value });
$("teach-scene").onclick = () => send("teach_scene");
$("teach-try").onclick = () => send("teach_try");
$("teach-arm-pick").onclick = () => send("teach_arm", { kind: "pick" });
$("teach-arm-place").onclick = () => send("teach_arm", { kind: "place" });
$("teach-save").onclick = () => send("teach_save", teachFields());
$("teach-abandon").onclick = () => send("teach_abandon");
$("teach-episodes").onclick = (event) => {
  const name = event.target.dataset.delete;
  if (name && confirm(`Delete ${name}?`)) send("teach_delete", { dataset: $("teach-dataset").value, episode: name });
};
// pointerup, not click: its offsetX/Y are fractional CSS pixels inside the border (a click's are whole).
$("render-rgb").onpointerup = (event) => {
  const img = event.currentTarget;
  if (!teachScene) { showError("teach: prepare a scene to teach on before clicking on a view"); return; }
  // The click's continuous pixel coordinates in the rendered view (pixel centres at integers),
  // sent with the id of the render it was made on.
  const u = event.offsetX * img.naturalWidth / img.clientWidth - 0.5;
  const v = event.offsetY * img.naturalHeight / img.clientHeight - 0.5;
  const kind = $("teach-kind-place").checked ? "place" : "pick";
  send("teach_click", {
    kind, u, v, render_id: renderId, angle_deg: parseFloat($("teach-angle").value) || 0, task: $("teach-task").value,
  });
  if (kind === "pick") $("teach-kind-place").checked = true;  // the place comes next
};

$("history").onclick = (event) => {
  const id = event.target.dataset.mark;
  if (id) send("mark", { id, seated: event.target.dataset.seated === "true" });
};
connect();
