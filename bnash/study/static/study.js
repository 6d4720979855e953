// bnash study: a participant's session. The server keeps where the session is; this page asks it
// (/api/study/page) and draws that page: a text (consent, instructions, the end with its
// completion code), a game (game.js, on /study/ws: the server picks the round), or the questions
// after a game. Answers are sent as they are given; a page turns only when the server says so.
"use strict";
const study = { page: null, acked: [], afterGame: false, takenOver: false, saving: new Set() };
window.bnashStudy = study;  // for the tests to look at

async function api(path, body) {
  const init = body === undefined ? {} : { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) };
  const response = await fetch(path, { credentials: "same-origin", ...init });
  let data = {};
  try { data = await response.json(); } catch (err) { data = {}; }
  if (!response.ok) {
    const err = new Error(data.error || `the server answered ${response.status}`);
    err.status = response.status;
    throw err;
  }
  return data;
}

function notice(text) {
  $("notice").hidden = text === null;
  $("notice").textContent = text || "";
}

async function load() {
  try {
    show(await api("/api/study/page"));
  } catch (err) {
    notice(`${err.message}. Reload the page to try again.`);
  }
}

function leaveGame() {
  const ws = bnash.ws;
  bnash.ws = null;  // this page's game is over: the keys are the page's again, and the next game opens its own connection
  if (ws) ws.close();
}

function show(page) {
  study.page = page;
  notice(null);
  if (page.kind !== "game") leaveGame();
  for (const id of ["text", "game", "panel", "questions"]) $(id).hidden = true;
  $("setup").textContent = page.round ? `${page.progress} · ${page.round.label}` : page.progress;
  if (page.kind === "game") return showGame(page);
  if (page.kind === "questions") return showQuestions(page);
  return showText(page);
}

// --- text pages: a little Markdown (headings, lists, paragraphs, **bold**, *italics*), as DOM nodes ---
function inline(parent, text) {
  for (const part of text.split(/(\*\*[^*]+\*\*|\*[^*]+\*)/)) {
    if (part.startsWith("**") && part.endsWith("**") && part.length > 4) {
      parent.appendChild(document.createElement("strong")).textContent = part.slice(2, -2);
    } else if (part.startsWith("*") && part.endsWith("*") && part.length > 2) {
      parent.appendChild(document.createElement("em")).textContent = part.slice(1, -1);
    } else if (part) {
      parent.appendChild(document.createTextNode(part));
    }
  }
}

function renderText(box, text) {
  box.replaceChildren();
  for (const block of text.split(/\n\s*\n/)) {
    const lines = block.split("\n").map((l) => l.trim()).filter((l) => l);
    if (!lines.length) continue;
    const heading = lines[0].match(/^(#{1,3})\s+(.*)$/);
    if (heading && lines.length === 1) {
      inline(box.appendChild(document.createElement(`h${heading[1].length + 1}`)), heading[2]);
    } else if (lines.every((l) => /^[-*]\s/.test(l) || !/^\S/.test(l))) {
      const list = box.appendChild(document.createElement("ul"));
      let item = null;
      for (const line of block.split("\n")) {
        if (/^\s*[-*]\s/.test(line)) { item = list.appendChild(document.createElement("li")); inline(item, line.replace(/^\s*[-*]\s/, "")); }
        else if (item && line.trim()) inline(item, " " + line.trim());
      }
    } else {
      inline(box.appendChild(document.createElement("p")), lines.join(" "));
    }
  }
}

function showText(page) {
  $("text").hidden = false;
  renderText($("text-body"), page.text);
  $("code-block").hidden = page.kind !== "end";
  if (page.kind === "end") $("code").textContent = page.completion_code;
  $("next").hidden = page.kind === "end";
  $("next").textContent = page.kind === "consent" ? "I agree" : "Continue";
}

async function advance() {
  const page = study.page;
  try {
    show(await api("/api/study/advance", { step: page.step }));
  } catch (err) {
    if (err.status === 409) return load();
    if (page.kind === "questions") $("form-error").textContent = err.message;
    else notice(err.message);
  }
}

// --- a game page ---
function showGame(page) {
  $("game").hidden = false;
  $("panel").hidden = false;
  study.afterGame = false;
  $("score").textContent = "0"; $("time").textContent = "–"; $("step").textContent = "–";
  overlay("Connecting to the server…", false);
  connect("/study/ws", {
    onHello: (hello) => {
      if (hello.round === null) return load();  // the session is on another page (another tab moved it on)
      bnash.hello = hello;
      const intro = hello.round.practice ? "This is a practice game." : `${hello.round.label}.`;
      overlay(`${intro} You are the ${hello.colour} chef. Cook onion soups with your partner: 3 onions in the pot, wait, take it out with a dish, serve it.`, true, "Start");
    },
    onEnd: (msg) => {
      if (msg.advanced) {
        study.afterGame = true;
        overlay(`Time is up: your team scored ${msg.score}.`, true, "Continue");
      } else {
        overlay("The game stopped before its end. Press Start to play this game again.", true, "Start");
      }
    },
    onError: (msg) => overlay(msg.message, !msg.limit, "Try again"),
    onOther: (msg) => {
      if (msg.type === "taken_over") { study.takenOver = true; overlay(msg.message, false); }
    },
    onClose: () => {
      if (!study.takenOver && !study.afterGame) overlay("The connection to the server closed. Reload the page to continue.", false);
    },
    onEnter: startOrContinue,
  });
}

function startOrContinue() {
  if (study.page === null || study.page.kind !== "game") return;
  if (study.afterGame) {
    leaveGame();
    return load();
  }
  startGame({ type: "start" });
}

// --- the questions after a game ---
function showQuestions(page) {
  $("questions").hidden = false;
  $("form-error").textContent = "";
  const form = $("form");
  form.replaceChildren();
  for (const q of page.questions) {
    const box = form.appendChild(document.createElement("fieldset"));
    box.dataset.question = q.id;
    const legend = box.appendChild(document.createElement("legend"));
    legend.textContent = q.required ? `${q.text} *` : q.text;
    const saved = legend.appendChild(document.createElement("span"));
    saved.className = "saved";
    const previous = page.answers[q.id];
    if (previous !== undefined) saved.textContent = "saved";
    if (q.kind === "likert") {
      const scale = box.appendChild(document.createElement("div"));
      scale.className = "scale";
      for (const point of q.points) {
        const label = scale.appendChild(document.createElement("label"));
        const input = label.appendChild(document.createElement("input"));
        input.type = "radio"; input.name = q.id; input.value = String(point.value);
        input.checked = previous === point.value;
        input.addEventListener("change", () => save(q.id, point.value, saved).catch(() => {}));
        label.appendChild(document.createElement("span")).textContent = point.label === String(point.value) ? point.label : `${point.value}: ${point.label}`;
      }
    } else {
      const area = box.appendChild(document.createElement("textarea"));
      area.name = q.id; area.maxLength = q.max_chars; area.value = previous === undefined ? "" : previous;
      area.dataset.saved = area.value;
      area.addEventListener("change", () => {
        const value = area.value;
        save(q.id, value, saved).then(() => { area.dataset.saved = value; }, () => {});
      });
    }
  }
}

function save(question, value, mark) {
  const saving = send(question, value, mark);
  study.saving.add(saving);
  saving.finally(() => study.saving.delete(saving)).catch(() => {});
  return saving;
}

async function send(question, value, mark) {
  const page = study.page;
  mark.textContent = "saving…";
  try {
    await api("/api/study/answer", { step: page.step, question, value });
    study.acked.push({ round: page.round.index, question, value });
    mark.textContent = "saved";
  } catch (err) {
    mark.textContent = "";
    if (err.status === 409) return load();
    $("form-error").textContent = err.message;
    throw err;
  }
}

async function submitQuestions(event) {
  event.preventDefault();
  const pending = [...$("form").querySelectorAll("textarea")].filter((a) => a.value !== a.dataset.saved);
  try {
    for (const area of pending) {
      const value = area.value;
      await save(area.name, value, area.closest("fieldset").querySelector(".saved"));
      area.dataset.saved = value;
    }
    await Promise.all([...study.saving]);  // every answer acknowledged before the page turns
  } catch (err) {
    return;
  }
  await advance();
}

$("next").addEventListener("click", advance);
$("start").addEventListener("click", startOrContinue);
$("submit").addEventListener("click", submitQuestions);
$("form").addEventListener("submit", submitQuestions);
load();
