// A scripted participant on bnash study's page (injected by test_study.py): every 100 ms it looks at
// the page the server put it on and does what a person would: agree, read on, start each game and
// press keys while it runs, answer the questions (a Likert point and a comment) and go on, until the
// completion code. It clicks the page's own buttons and presses keys on the document, so the page's
// own code does the rest. arguments[0]: a number that varies the answers between participants.
(function (seed) {
  if (window.bnashBot) return;
  const KEYS = ["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", " "];
  const bot = { seed, pages: [], keys: 0, code: null, done: false, chosen: [], clicked: null, lastStart: 0 };
  window.bnashBot = bot;
  const el = (id) => document.getElementById(id);
  const shown = (button) => !button.hidden && !button.disabled && button.style.display !== "none";

  function answer(page) {
    for (const box of el("form").querySelectorAll("fieldset")) {
      const radios = box.querySelectorAll("input[type=radio]");
      if (radios.length) {
        const radio = radios[(seed + page.round.index) % radios.length];
        radio.click();
        bot.chosen.push({ round: page.round.index, question: box.dataset.question, value: Number(radio.value) });
      }
      const area = box.querySelector("textarea");
      if (area) {
        area.value = `participant ${seed}, round ${page.round.index}:\nfine`;
        area.dispatchEvent(new Event("change"));
        bot.chosen.push({ round: page.round.index, question: box.dataset.question, value: area.value });
      }
    }
  }

  function tick() {
    const page = window.bnashStudy && window.bnashStudy.page;
    if (!page) return;
    if (bot.pages.length === 0 || bot.pages[bot.pages.length - 1].step !== page.step) bot.pages.push({ step: page.step, kind: page.kind });
    if (page.kind === "end") {
      bot.code = el("code").textContent;
      bot.done = true;
      clearInterval(bot.timer);
      return;
    }
    if (page.kind === "consent" || page.kind === "instructions") {
      if (bot.clicked !== page.step && shown(el("next"))) { bot.clicked = page.step; el("next").click(); }
    } else if (page.kind === "game") {
      if (window.bnash.playing) {
        const key = KEYS[(bot.keys + seed) % KEYS.length];
        document.dispatchEvent(new KeyboardEvent("keydown", { key, bubbles: true }));
        bot.keys += 1;
      } else if (shown(el("start")) && Date.now() - bot.lastStart > 1000) {
        bot.lastStart = Date.now();
        el("start").click();
      }
    } else if (page.kind === "questions" && bot.clicked !== page.step) {
      bot.clicked = page.step;
      answer(page);
      setTimeout(() => el("submit").click(), 150);
    }
  }
  bot.timer = setInterval(tick, 100);
})(arguments[0]);
