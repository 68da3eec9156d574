// How figures and goal states read on screen.
import { h } from "./dom.js";

export const STATUSES = ["queued", "running", "waiting_for_reset", "paused", "stopped", "finished", "failed", "interrupted"];
const STATUS_TEXT = { waiting_for_reset: "waiting for reset", stopping: "stopping…" };
export const ACTIVE = new Set(["queued", "running", "waiting_for_reset", "paused"]);

export function statusPill(status) {
  return h("span", { class: `pill pill-${status}`, testid: "run-status" }, STATUS_TEXT[status] ?? status);
}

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

/** "3 minutes ago", with the exact local time as a tooltip. */
export function when(iso) {
  if (!iso) return h("span", { class: "muted" }, "—");
  const date = new Date(iso);
  const seconds = (date.getTime() - Date.now()) / 1000;
  const [unit, size] = STEPS.find(([, size]) => Math.abs(seconds) >= size) ?? ["second", 1];
  return h("time", { datetime: iso, title: date.toLocaleString() }, RELATIVE.format(Math.round(seconds / size), unit));
}

export function plural(n, word) {
  return `${n} ${word}${n === 1 ? "" : "s"}`;
}
