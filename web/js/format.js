// How figures and goal states read on screen.
import { h } from "./dom.js";

export const STATUSES = ["queued", "running", "waiting_for_reset", "waiting_for_robot", "paused", "stopped", "finished", "failed",
  "interrupted"];
const STATUS_TEXT = { waiting_for_reset: "waiting for reset", waiting_for_robot: "waiting for robot", stopping: "stopping…" };
export const ACTIVE = new Set(["queued", "running", "waiting_for_reset", "waiting_for_robot", "paused"]);
// the clock runs (a paused run's stands still; a run waiting for its robot is still under way)
const MOVING = new Set(["running", "waiting_for_reset", "waiting_for_robot"]);

/** A goal state in the paper's terms, e.g. "slider open · cabinet closed": the task space's own
 *  label (sent with the task graph once the run is built), else its id. */
export function goalLabel(run, goal) {
  if (goal === null || goal === undefined) return "—";
  return run?.goal_labels?.[goal] ?? `state ${goal}`;
}

/** Whether element i is away from its reset position in goal state `goal` (bit i, core/interfaces.py). */
export function isOpen(goal, i) {
  return ((goal >> i) & 1) === 1;
}

export function goalCount(run) {
  return run?.goal_labels?.length || 2 ** (run?.config?.elements?.length ?? 0);
}

export function percent(x) {
  return x === null || x === undefined ? "—" : `${Math.round(x * 100)}%`;
}

export function number(x, digits = 2) {
  return x === null || x === undefined ? "—" : Number(x).toFixed(digits);
}

const RELATIVE = new Intl.RelativeTimeFormat(undefined, { numeric: "auto" });
const STEPS = [["year", 31536000], ["month", 2592000], ["day", 86400], ["hour", 3600], ["minute", 60], ["second", 1]];

function relative(date) {
  const seconds = (date.getTime() - Date.now()) / 1000;
  const [unit, size] = STEPS.find(([, size]) => Math.abs(seconds) >= size) ?? ["second", 1];
  return RELATIVE.format(Math.round(seconds / size), unit);
}

/** The helpers that make nodes, for a node factory with h()'s call shape: dom.js's (real DOM nodes)
 *  or Preact's (ui.js: vnodes that a live view patches). */
export function nodesWith(h) {
  function statusPill(status) {
    return h("span", { class: `pill pill-${status}`, testid: "run-status" }, STATUS_TEXT[status] ?? status);
  }

  /** "3 minutes ago", with the exact local time as a tooltip; it ticks (see `tick`). */
  function when(iso) {
    if (!iso) return h("span", { class: "muted" }, "—");
    const date = new Date(iso);
    return h("time", { datetime: iso, title: date.toLocaleString(), "data-tick": "when" }, relative(date));
  }

  /** `seconds` as a duration that counts on once a second while `ticking` (it started `seconds` ago). */
  function counting(seconds, ticking, attrs = {}) {
    const tick = ticking ? { "data-tick": "since", "data-at": Date.now() - seconds * 1000 } : {};
    return h("span", { ...attrs, ...tick }, duration(seconds));
  }

  /** A run's elapsed time (the server's elapsed_s, its pauses left out), counting on while the run
   *  moves; standing still while it is paused, and once it ended, how long it took. */
  function elapsed(run) {
    if (run.elapsed_s === null || run.elapsed_s === undefined) return null;
    return counting(run.elapsed_s, MOVING.has(run.status), { testid: "run-elapsed" });
  }

  /** "3 min so far", "3 min so far, paused" or, once the run ended, "took 3 min". */
  function elapsedText(run) {
    const time = elapsed(run);
    if (!time) return null;
    if (!ACTIVE.has(run.status)) return ["took ", time];
    return [time, run.status === "paused" ? " so far, paused" : " so far"];
  }

  /** "about 3 min left" for the current phase, counting down (nothing without an estimate). */
  function eta(run) {
    if (run.eta_s === null || run.eta_s === undefined) return null;
    return h("span", { testid: "run-eta", "data-tick": "until", "data-at": Date.now() + run.eta_s * 1000 },
      `about ${duration(run.eta_s)} left`);
  }
  return { statusPill, when, counting, elapsed, elapsedText, eta };
}

export const { statusPill, when, counting, elapsed, elapsedText, eta } = nodesWith(h);

/** "09:31" in the operator's own time zone. */
export function localTime(iso) {
  return new Date(iso).toLocaleTimeString([], { hour: "2-digit", minute: "2-digit" });
}

/** 75 → "1 min 15 s", 4000 → "1 h 7 min". */
export function duration(seconds) {
  const s = Math.max(0, Math.round(seconds));
  if (s < 60) return `${s} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min${s % 60 ? ` ${s % 60} s` : ""}`;
  return `${Math.floor(s / 3600)} h${Math.floor((s % 3600) / 60) ? ` ${Math.floor((s % 3600) / 60)} min` : ""}`;
}

const TICKS = {
  when: (el) => relative(new Date(el.getAttribute("datetime"))),
  since: (el) => duration((Date.now() - Number(el.dataset.at)) / 1000),
  until: (el) => `about ${duration(Math.max(0, Number(el.dataset.at) - Date.now()) / 1000)} left`,
};

/** Relative times, elapsed times and estimates on the page move on by themselves, once a second. */
export function startTicking() {
  setInterval(() => {
    for (const el of document.querySelectorAll("[data-tick]")) {
      const text = TICKS[el.dataset.tick](el);
      // the text node itself is patched, not replaced: a view's renderer (Preact) keeps its own reference to it
      const only = el.childNodes.length === 1 && el.firstChild.nodeType === Node.TEXT_NODE ? el.firstChild : null;
      if (only) { if (only.data !== text) only.data = text; } else el.textContent = text;
    }
  }, 1000);
}

const PHASE_TEXT = {
  starting: "starting", demos: "generating demos", pretraining: "pretraining", practising: "practising",
  evaluating: "evaluating", waiting_for_reset: "waiting for reset", waiting_for_robot: "waiting for robot",
  paused: "paused", stopping: "stopping…",
};
const PHASE_UNIT = { demos: "toggles", pretraining: "updates", practising: "episodes", evaluating: "passes" };

/** What the run does now, e.g. "pretraining 120 / 400 updates", or where it paused, "paused in
 *  pretraining 120 / 400 updates" (null for a status that says it all). */
export function phaseText(run) {
  const p = run.phase_progress;
  if (run.phase === "paused" && p?.phase && PHASE_UNIT[p.phase]) {
    return `paused in ${PHASE_TEXT[p.phase]} ${p.done} / ${p.total} ${PHASE_UNIT[p.phase]}`;
  }
  const text = PHASE_TEXT[run.phase];
  if (!text || run.phase === run.status) return null;
  return p && PHASE_UNIT[run.phase] ? `${text} ${p.done} / ${p.total} ${PHASE_UNIT[run.phase]}` : text;
}

export function plural(n, word) {
  return `${n} ${word}${n === 1 ? "" : "s"}`;
}
