// The game on a page: the server runs it; this draws its frames and what the agent thinks, and
// sends the key presses. Shared by bnash play's page (play.js) and bnash study's (study.js), which
// say what to do on hello, end and error. Messages are described in bnash/play/server.py.
"use strict";
const KEYS = { ArrowUp: "north", ArrowDown: "south", ArrowRight: "east", ArrowLeft: "west", " ": "interact" };
const TYPE_COLOURS = ["#e2602a", "#3c8dde", "#8fc43a", "#c05ad8", "#e8c030", "#40c0b0"];
const $ = (id) => document.getElementById(id);
const bnash = { ws: null, hello: null, playing: false, trace: [], last: null, hooks: {} };
window.bnash = bnash;  // for researchers (and the tests) to look at

// hooks: onHello(hello), onEnd(end), onError(error), onOther(message), onClose(), onEnter()
function connect(path, hooks) {
  bnash.hooks = hooks;
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}${path}`);
  bnash.ws = ws;
  ws.onmessage = (event) => handle(JSON.parse(event.data));
  ws.onclose = () => { bnash.playing = false; if (bnash.ws === ws && hooks.onClose) hooks.onClose(); };
  return ws;
}

function overlay(text, button, label) {
  $("overlay").classList.toggle("hidden", text === null);
  if (text !== null) $("message").textContent = text;
  $("start").disabled = !button;
  $("start").style.display = button ? "" : "none";
  if (label) $("start").textContent = label;
}

// Ask the server for a new game with the start message `message`; false if no game can start now.
function startGame(message) {
  if (!bnash.ws || bnash.ws.readyState !== WebSocket.OPEN || bnash.playing) return false;
  bnash.trace = [];
  $("start").blur();  // space is the interact key: it must not press the button again
  bnash.ws.send(JSON.stringify(message));
  overlay("Starting…", false);
  return true;
}

function handle(msg) {
  bnash.last = msg;
  const hooks = bnash.hooks;
  if (msg.type === "hello") return hooks.onHello(msg);
  if (msg.type === "state") return showState(msg);
  if (msg.type === "agent") return showAgent(msg);
  if (msg.type === "end") {
    bnash.playing = false;
    return hooks.onEnd(msg);
  }
  if (msg.type === "error") return hooks.onError(msg);
  if (hooks.onOther) hooks.onOther(msg);
}

function showState(msg) {
  bnash.lastState = msg;
  if (!bnash.playing) { bnash.playing = true; overlay(null); }
  if (msg.frame) $("frame").src = msg.frame;
  $("score").textContent = msg.score;
  const left = Math.max(0, msg.time_left_s);
  $("time").textContent = `${Math.floor(left / 60)}:${String(Math.floor(left % 60)).padStart(2, "0")}`;
  $("step").textContent = `${msg.t} / ${msg.horizon_steps}`;
  if ($("lateness")) $("lateness").textContent = `${msg.lateness_ms.toFixed(1)} ms`;
}

function showAgent(msg) {
  if (!$("belief-block")) return;  // a page that does not show what the agent thinks
  $("agent-ms").textContent = msg.agent_ms === null ? "–" : `${msg.agent_ms.toFixed(1)} ms`;
  $("belief-block").style.display = msg.kind === "bayes_nash" ? "" : "none";
  if (msg.kind !== "bayes_nash") return;
  const box = $("belief");
  if (box.children.length !== msg.types.length) {
    box.innerHTML = "";
    msg.types.forEach((name, i) => {
      const row = document.createElement("div");
      row.className = "type";
      row.innerHTML = `<div class="label"><span></span><span class="p"></span></div><div class="bar"><div class="fill"></div></div>`;
      row.querySelector(".label span").textContent = name;
      row.querySelector(".fill").style.background = TYPE_COLOURS[i % TYPE_COLOURS.length];
      box.appendChild(row);
    });
  }
  msg.belief.forEach((p, i) => {
    const row = box.children[i];
    row.classList.toggle("chosen", i === msg.chosen);
    row.querySelector(".fill").style.width = `${(100 * p).toFixed(1)}%`;
    row.querySelector(".p").textContent = p.toFixed(2);
  });
  $("chosen").textContent = msg.types[msg.chosen];
  $("equilibria").textContent = msg.num_equilibria === null ? "–" : msg.num_equilibria;
  $("pareto").textContent = msg.num_pareto === null ? "–" : msg.num_pareto;
  bnash.trace.push(msg.belief);
  drawTrace(msg.types.length);
}

function drawTrace(numTypes) {
  // The belief over the game so far: one line per type, time left to right.
  const canvas = $("trace"), ctx = canvas.getContext("2d");
  const n = bnash.hello ? bnash.hello.horizon_steps : bnash.trace.length;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  for (let k = 0; k < numTypes; k++) {
    ctx.strokeStyle = TYPE_COLOURS[k % TYPE_COLOURS.length];
    ctx.beginPath();
    bnash.trace.forEach((b, t) => {
      const x = (t / Math.max(1, n)) * canvas.width, y = (1 - b[k]) * (canvas.height - 4) + 2;
      if (t === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    });
    ctx.stroke();
  }
}

document.addEventListener("keydown", (event) => {
  const action = KEYS[event.key];
  if (action === undefined) {
    if (event.key === "Enter" && !bnash.playing && bnash.hooks.onEnter) bnash.hooks.onEnter();
    return;
  }
  if (!bnash.ws) return;  // no game on this page: the keys are the page's own
  event.preventDefault();  // arrows and space must not scroll the page
  if (bnash.playing && bnash.ws.readyState === WebSocket.OPEN) bnash.ws.send(JSON.stringify({ type: "action", action }));
});
