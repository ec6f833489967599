// The page of `prefevo serve`: two replays side by side, the answers, the live panel.
// It never waits on the search: it polls /api/state and loads a pair once one is ready.
// When the server cannot be reached it stops taking answers and keeps polling, so it
// carries on by itself once the server is back (a restart keeps the session's tokens).
import { RobotView } from "./viewer.js";
import { drawChart, drawMap, mapBounds } from "./map.js";

const $ = (id) => document.getElementById(id);
const csrf = document.querySelector('meta[name="csrf-token"]').content;

// A request with no reply by then counts as the server being unreachable.
const REQUEST_TIMEOUT_MS = 8000;
const ANSWER_BUTTONS = ["answer-left", "answer-cant", "answer-right"];

const ui = {
  scene: null,
  status: "loading",
  online: true, // false while the server cannot be reached
  question: null, // the question on screen, once its pair is loaded
  preparedAt: null, // when the server offered that pair: a new value means it offered it anew
  shownAt: 0, // performance.now() when that pair was put on screen
  loading: null, // a question whose pair is being fetched
  answering: false,
  playing: true,
  t: 0,
  frames: 1,
  frameSeconds: 0.1,
  speed: 2,
  bounds: null,
  replays: { left: null, right: null },
  keys: { left: null, right: null }, // the policies of the pair on screen
  best: null,
  bestOpen: false,
  lastState: null,
};
const views = {};

const STATUS_TEXT = {
  loading: "Loading…",
  answer: "Which robot do you like more? Answer with ← → ↓ or the buttons.",
  evolving: "Thanks — the search is evolving robots with what it has learned…",
  // a crowd's member (prefevo study, crowd = k) who has answered the pair on screen
  waiting: "Thanks — waiting for the others of your group to answer this pair…",
  // the page of prefevo serve and of a study's participant: words right for both
  offline:
    "Cannot reach the server. Your answers so far are kept; this page reconnects by " +
    "itself once the server is back (if it has stopped, whoever runs it starts the " +
    "same command again: if that is not you, tell them).",
  unknown:
    "The server no longer knows this page: open your link again (the one you were " +
    "given, or, if you run the server, the one it printed).",
  "done-asking":
    "No more questions: a robot you saw got past the barrier, so from here the fitness " +
    "function guides the search (the paper's FS-PPL). Watch the best robot at any time.",
  finished: "The search has run all its generations. Watch the best robot.",
  error: "The search stopped with an error",
};

async function api(path, options = {}) {
  const headers = { Accept: "application/json" };
  if (options.body !== undefined) {
    headers["Content-Type"] = "application/json";
    headers["X-CSRF-Token"] = csrf;
  }
  let response;
  let body = null;
  try {
    response = await fetch(path, {
      credentials: "same-origin",
      ...options,
      headers,
      signal: AbortSignal.timeout(REQUEST_TIMEOUT_MS),
    });
    body = await response.json();
  } catch (error) {
    // no reply (refused, cut off, timed out), or a reply cut short: the server is away
    if (!response || response.ok) {
      const failure = new Error("cannot reach the server");
      failure.unreachable = true;
      throw failure;
    }
    body = null; // an error reply without a JSON body
  }
  if (!response.ok) {
    const failure = new Error((body && body.error) || `HTTP ${response.status}`);
    failure.status = response.status;
    throw failure;
  }
  return body;
}

function requestId() {
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
}

function setMessage(text) {
  $("message").textContent = text || "";
}

// One rule for the buttons and the keys: an answer is taken only for a pair on
// screen, while the server can be reached and nothing else is being sent.
function answerable() {
  return (
    ui.online &&
    ui.status === "answer" &&
    ui.question !== null &&
    ui.loading === null &&
    !ui.answering
  );
}

function updateControls() {
  const on = answerable();
  for (const id of ANSWER_BUTTONS) $(id).disabled = !on;
  const canUndo = ui.lastState !== null && ui.lastState.can_undo;
  $("undo").disabled = !(ui.online && canUndo && !ui.answering);
}

// The server is away ("offline") or no longer takes this page ("unknown"): nothing
// can be sent until a poll gets through again.
function showUnreachable(status) {
  ui.online = false;
  ui.status = status;
  document.body.dataset.status = status;
  $("status").textContent = STATUS_TEXT[status];
  updateControls();
}

// --- the state and the pair ------------------------------------------------------

async function refresh() {
  let state;
  try {
    state = await api("/api/state");
  } catch (error) {
    if (error.unreachable) showUnreachable("offline");
    else if (error.status === 401) showUnreachable("unknown");
    else {
      ui.status = "error";
      $("status").textContent = `The server does not answer (${error.message}).`;
      document.body.dataset.status = "error";
      updateControls();
    }
    return;
  }
  ui.online = true;
  ui.lastState = state;
  ui.status = state.status;
  document.body.dataset.status = state.status;
  let text = STATUS_TEXT[state.status] || state.status;
  if (state.status === "error" && state.error) text += `: ${state.error}`;
  if (state.status === "evolving") text += ` (generation ${state.generation})`;
  $("status").textContent = text;
  $("stat-preferences").textContent = String(state.preferences);
  $("stat-generation").textContent = `${state.generation} / ${state.generations}`;
  $("stat-best").textContent = state.best_d_end === null ? "–" : `${state.best_d_end.toFixed(2)} m`;
  drawChart($("chart"), state.history);
  const waiting = state.status !== "answer";
  $("waiting").hidden = !waiting;
  if (waiting) {
    $("waiting").querySelector("p").textContent =
      state.status === "evolving" ? "The search is evolving the next robots…" : text;
    if (ui.question !== null) {
      ui.question = null;
      document.body.dataset.question = "";
    }
  } else if (
    (state.question !== ui.question || state.prepared_at !== ui.preparedAt) &&
    state.question !== ui.loading
  ) {
    // a new pair, or the same one offered anew (the server restarted, or an undo
    // elsewhere): its time on screen starts again, since the server checks the
    // viewing time against how long it has offered the pair
    ui.question = null;
    await loadPair(state.question);
  }
  updateControls();
}

async function loadPair(question) {
  ui.loading = question;
  updateControls();
  try {
    const { pair } = await api("/api/pair");
    if (!pair) return;
    // the same robots again (offered anew): keep the replays where they are
    const same =
      ui.replays.left !== null &&
      pair.left.key === ui.keys.left &&
      pair.right.key === ui.keys.right;
    ui.keys = { left: pair.left.key, right: pair.right.key };
    ui.replays.left = pair.left.replay;
    ui.replays.right = pair.right.replay;
    views.left.setReplay(pair.left.replay);
    views.right.setReplay(pair.right.replay);
    ui.frames = pair.left.replay.frames;
    ui.frameSeconds = pair.left.replay.frame_seconds;
    ui.bounds = mapBounds(ui.scene, [pair.left.replay, pair.right.replay]);
    if (!same) ui.t = 0;
    ui.question = pair.question;
    ui.preparedAt = pair.prepared_at;
    document.body.dataset.question = String(pair.question);
    $("waiting").hidden = true;
    setMessage(`Pair ${pair.question + 1} (generation ${pair.generation}).`);
    draw(true);
    ui.shownAt = performance.now();
  } catch (error) {
    if (error.unreachable) showUnreachable("offline");
    else setMessage(`Could not load the pair: ${error.message}`);
  } finally {
    ui.loading = null;
    updateControls();
  }
}

// --- answers ------------------------------------------------------------------------

async function answer(choice) {
  if (!answerable()) return;
  ui.answering = true;
  updateControls();
  // measured here, once: a retry sends the same body, as it is the same answer
  const viewed = Math.max(0, Math.floor(performance.now() - ui.shownAt));
  const body = JSON.stringify({
    question: ui.question,
    choice,
    request_id: requestId(),
    viewed_ms: viewed,
  });
  const label = { left: "left", right: "right", cant_tell: "can't tell" }[choice];
  try {
    // the same request id is stored once, so a lost reply can be retried safely
    for (let attempt = 0; ; attempt++) {
      try {
        await api("/api/answer", { method: "POST", body });
        break;
      } catch (error) {
        if (error.status || attempt >= 2) throw error;
        await new Promise((resolve) => setTimeout(resolve, 300));
      }
    }
    setMessage(`Saved: ${label}.`);
    ui.question = null;
    document.body.dataset.question = "";
  } catch (error) {
    if (error.unreachable) {
      // it may have been stored before the reply was lost: the state says, once back
      setMessage(`Not saved, as far as this page knows: it ${error.message}.`);
      showUnreachable("offline");
    } else setMessage(`Not saved: ${error.message}`);
  } finally {
    ui.answering = false;
    await refresh();
  }
}

async function undo() {
  if (ui.answering || !ui.online) return;
  ui.answering = true;
  updateControls();
  try {
    const { undone } = await api("/api/undo", {
      method: "POST",
      body: JSON.stringify({ request_id: requestId() }),
    });
    setMessage(`Undone: your answer to pair ${undone.question + 1}. It comes back in a moment.`);
    ui.question = null;
  } catch (error) {
    setMessage(`Nothing undone: ${error.message}`);
    if (error.unreachable) showUnreachable("offline");
  } finally {
    ui.answering = false;
    await refresh();
  }
}

// --- the best robot -------------------------------------------------------------

async function openBest() {
  try {
    const { best } = await api("/api/best");
    if (!best) {
      setMessage("No generation has been evaluated yet.");
      return;
    }
    if (!views.best) views.best = new RobotView(document.querySelector('#best .view3d'), ui.scene);
    ui.best = best;
    views.best.setReplay(best.replay);
    ui.bestBounds = mapBounds(ui.scene, [best.replay]);
    $("best-caption").textContent =
      `The best robot of generation ${best.generation}: it ends ${best.d_end.toFixed(2)} m from the light`;
    $("best").hidden = false;
    ui.bestOpen = true;
    if (ui.frames <= 1) {
      ui.frames = best.replay.frames;
      ui.frameSeconds = best.replay.frame_seconds;
    }
    draw(true);
  } catch (error) {
    setMessage(`Could not load the best robot: ${error.message}`);
  }
}

function closeBest() {
  $("best").hidden = true;
  ui.bestOpen = false;
}

// --- the clock and drawing ----------------------------------------------------------

let lastDrawn = -1;
function draw(force = false) {
  if (!force && ui.t === lastDrawn) return;
  lastDrawn = ui.t;
  for (const side of ["left", "right"]) {
    if (ui.replays[side]) {
      views[side].show(ui.t);
      drawMap(document.querySelector(`#${side} .map`), ui.scene, ui.replays[side], ui.t, ui.bounds);
    }
  }
  if (ui.bestOpen && ui.best) {
    const t = Math.min(ui.t, ui.best.replay.frames - 1);
    views.best.show(t);
    drawMap(document.querySelector("#best .map"), ui.scene, ui.best.replay, t, ui.bestBounds);
  }
  const last = Math.max(1, ui.frames - 1);
  $("scrub").value = String(Math.round((ui.t / last) * 1000));
  $("clock").textContent = `${(ui.t * ui.frameSeconds).toFixed(1)} s`;
}

let previous = performance.now();
let sinceDraw = 0;
function tick(now) {
  const dt = Math.min(0.25, (now - previous) / 1000);
  previous = now;
  if (ui.playing && ui.frames > 1) {
    ui.t += (dt / ui.frameSeconds) * ui.speed;
    if (ui.t > ui.frames - 1) ui.t = 0; // replays loop
  }
  sinceDraw += dt;
  if (sinceDraw >= 1 / 30) {
    // 30 frames a second is smooth, and spares the cores the search runs on
    sinceDraw = 0;
    draw();
  }
  requestAnimationFrame(tick);
}

function setPlaying(on) {
  ui.playing = on;
  $("play").textContent = on ? "Pause" : "Play";
}

// --- start --------------------------------------------------------------------------

function bind() {
  $("answer-left").addEventListener("click", () => answer("left"));
  $("answer-right").addEventListener("click", () => answer("right"));
  $("answer-cant").addEventListener("click", () => answer("cant_tell"));
  $("undo").addEventListener("click", undo);
  $("play").addEventListener("click", () => setPlaying(!ui.playing));
  $("scrub").addEventListener("input", (event) => {
    setPlaying(false);
    ui.t = (Number(event.target.value) / 1000) * Math.max(1, ui.frames - 1);
    draw(true);
  });
  $("speed").addEventListener("change", (event) => {
    ui.speed = Number(event.target.value);
  });
  $("watch-best").addEventListener("click", openBest);
  $("close-best").addEventListener("click", closeBest);
  document.addEventListener(
    "keydown",
    (event) => {
      if (event.altKey || event.ctrlKey || event.metaKey) return;
      const keys = { ArrowLeft: "left", ArrowRight: "right", ArrowDown: "cant_tell" };
      if (keys[event.key]) {
        event.preventDefault();
        event.stopPropagation();
        if (!ui.bestOpen) answer(keys[event.key]);
      } else if (event.key === " ") {
        event.preventDefault();
        setPlaying(!ui.playing);
      } else if (event.key === "u" || event.key === "U") {
        if (!$("undo").disabled) undo();
      } else if (event.key === "Escape") {
        closeBest();
      }
    },
    true,
  );
}

async function main() {
  ui.scene = await api("/api/scene");
  views.left = new RobotView(document.querySelector("#left .view3d"), ui.scene);
  views.right = new RobotView(document.querySelector("#right .view3d"), ui.scene);
  ui.bounds = mapBounds(ui.scene, []);
  for (const side of ["left", "right"]) {
    drawMap(document.querySelector(`#${side} .map`), ui.scene, null, 0, ui.bounds);
  }
  bind();
  await refresh();
  requestAnimationFrame(tick);
  const poll = async () => {
    await refresh();
    // quicker while a pair is awaited, so the next one shows as soon as it is ready;
    // once a second while the server is away, to come back soon after it does
    setTimeout(poll, ui.status === "answer" || !ui.online ? 1000 : 200);
  };
  setTimeout(poll, 300);
}

// For tests and the curious: what the page shows.
window.prefevo = {
  get question() {
    return ui.question;
  },
  get status() {
    return ui.status;
  },
  renderedFrames: (side) => (views[side] ? views[side].renderedFrames : 0),
  robotPixels: (side) => (views[side] ? views[side].robotPixels() : 0),
  wallCentres: (side) => (views[side] ? views[side].wallCentres() : []),
};

main().catch((error) => {
  $("status").textContent = `The page could not start: ${error.message}`;
  document.body.dataset.status = "error";
});
