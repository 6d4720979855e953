// The researcher's progress table: /api/researcher/progress every 2 s, drawn as text (never as HTML).
"use strict";
const $ = (id) => document.getElementById(id);

function cell(row, text) { row.appendChild(document.createElement("td")).textContent = text; }

function status(s) {
  if (s.finished) return "finished";
  if (s.dropped) return `dropped (${s.dropped_reason})`;
  return s.connected ? "playing" : "active";
}

async function refresh() {
  try {
    const response = await fetch("/api/researcher/progress", { credentials: "same-origin" });
    if (!response.ok) throw new Error(`the server answered ${response.status}`);
    const data = await response.json();
    const tokens = data.tokens ? `, ${data.tokens.used} of ${data.tokens.total} links used` : "";
    $("summary").textContent = `study ${data.study}: ${data.sessions.length} sessions, ${data.sessions.filter((s) => s.finished).length} finished${tokens}; conditions ${data.conditions.join(", ")}`;
    const body = $("rows");
    body.replaceChildren();
    for (const s of data.sessions) {
      const row = body.appendChild(document.createElement("tr"));
      cell(row, s.participant);
      cell(row, s.token_hash);
      cell(row, s.order.join(" → "));
      cell(row, `${s.step + 1}/${s.pages} ${s.page}`);
      cell(row, s.round === null ? "" : `${s.round} (${s.condition})`);
      cell(row, s.games_started);
      cell(row, s.scores.map((g) => `${g.practice ? "practice" : g.condition}: ${g.score}${g.ended === "finished" ? "" : ` (${g.ended})`}`).join("; "));
      cell(row, s.live ? `playing, score ${s.live.score} at step ${s.live.t}/${s.live.horizon_steps}` : "");
      cell(row, status(s));
      cell(row, s.last_utc);
    }
    const st = data.stats;
    $("stats").textContent = `games live ${st.games_live}, started ${st.games_started}; messages rate-limited ${st.rate_limited}, malformed ${st.ignored_messages}; tick lateness p95 ${st.lateness_ms.p95 ?? "–"} ms`;
  } catch (err) {
    $("summary").textContent = `${err.message}; retrying`;
  }
}
refresh();
setInterval(refresh, 2000);
