// bnash play: the page. One game at a time with the server's one agent (game.js draws it); the
// participant id comes from the address, ?participant=7.
"use strict";
const participant = new URLSearchParams(location.search).get("participant");

function start() {
  startGame({ type: "start", participant: participant === null ? null : Number(participant) });
}

function setup(hello) {
  bnash.hello = hello;
  const you = `you are ${hello.colour} (player ${hello.human_seat})`;
  $("setup").textContent = `${hello.layout.name} · ${you} · partner: ${hello.agent} · ${hello.horizon_steps} steps of ${hello.tick_ms} ms`;
  $("agent-name").textContent = hello.agent;
  overlay(`You are the ${hello.colour} chef. Cook onion soups with your partner: 3 onions in the pot, wait, take it out with a dish, serve it.`, true, "Start");
}

connect("/ws", {
  onHello: setup,
  onEnd: (msg) => {
    const kept = msg.recorded ? ` Recorded as play game ${msg.game}.` : "";
    overlay(`Game over: score ${msg.score} in ${msg.steps} steps.${kept}`, true, "Play again");
  },
  onError: (msg) => overlay(msg.message, true, "Try again"),
  onClose: () => overlay("The connection to the server closed. Reload the page to play again.", false),
  onEnter: start,
});
$("start").addEventListener("click", start);
