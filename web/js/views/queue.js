// What the page knows of the server (GET /api/info, fetched once per page load): whether the 3D
// view runs, how many runs train at once and why, and what each preset does that a run's config
// does not say (when it evaluates, a failed task's path length). And why a run waits: the runs that
// hold the training slots and the queued runs ahead of it.
import { api } from "../api.js";

let info = null;
let fetched = null;

/** The server's info; {viser: false} while it cannot be fetched. */
export function serverInfo() {
  fetched ??= api("/info").then((answer) => (info = answer)).catch(() => {
    fetched = null;
    return { viser: false, presets: {} };
  });
  return fetched;
}

/** {eval_every, max_high_level_steps} of a preset, once the info is in (else undefined). */
export function presetFacts(preset) {
  return info?.presets?.[preset];
}

// Runs that hold a training slot: a paused run keeps its worker (app/runs/scheduler.py).
const HOLDING = ["running", "waiting_for_reset", "waiting_for_robot", "paused"];
const STATUS_WORDS = { running: "running", waiting_for_reset: "waiting for a reset", waiting_for_robot: "waiting for its robot", paused: "paused" };

/** The runs a new or queued run waits behind: {slots, reason, holding: [run], ahead: [run]} (ahead:
 *  queued runs started before `run`, first come first served; all of them for a run not started yet). */
export async function waitingBehind(run = null) {
  const [server, ...pages] = await Promise.all([serverInfo(),
    ...[...HOLDING, "queued"].map((status) => api(`/runs?status=${status}&limit=100`))]);
  const holding = pages.slice(0, HOLDING.length).flatMap((page) => page.items).sort((a, b) => a.id - b.id);
  const ahead = pages.at(-1).items.filter((r) => !run || r.id < run.id).sort((a, b) => a.id - b.id);
  return { slots: server.max_concurrent_runs ?? 1, reason: server.max_concurrent_runs_reason ?? "", holding, ahead };
}

const name = (r) => `#${r.id}${r.name ? ` (${r.name})` : ""}`;

function list(runs, words) {
  const named = runs.slice(0, 5).map((r) => `${name(r)}${words ? ` ${STATUS_WORDS[r.status] ?? r.status}` : ""}`);
  if (runs.length > 5) named.push(`${runs.length - 5} more`);
  return named.length <= 1 ? named.join("") : `${named.slice(0, -1).join(", ")} and ${named.at(-1)}`;
}

/** "This server trains 1 run at a time (chosen from this machine: …), so it waits behind run #3
 *  running, and after #4, queued before it; it starts by itself when a slot frees." */
export function behindText({ slots, reason, holding, ahead }, subject = "This run") {
  const rate = `This server trains ${slots === 1 ? "1 run" : `${slots} runs`} at a time${reason ? ` (${reason})` : ""}`;
  if (holding.length < slots && !ahead.length) return null; // a slot is free: it starts at once
  const behind = [holding.length && `behind ${holding.length === 1 ? "run" : "runs"} ${list(holding, true)}`,
    ahead.length && `after ${list(ahead, false)}, ${subject === "This run" ? "queued before it" : "already queued"}`].filter(Boolean).join(", and ");
  return `${rate}, so ${subject.toLowerCase()} waits ${behind}; it starts by itself when a slot frees.`;
}

/** The run page's note for a queued run ("Queued: …"), or null. */
export async function queueNote(run) {
  const text = behindText(await waitingBehind(run));
  return text ? `Queued: ${text}` : "Queued: a training slot is free, it starts in a moment.";
}
