// The banners that cannot be missed: a pending human reset, a pending setup (an evaluation task's
// start state that a human sets on a robot, beside the robot's own live reading), and a robot that
// stopped answering. They sit above every page, not only the run's own, because an operator watching
// another run must still be told that the robot is waiting for them. An operator who is not looking is
// told too: the tab's title and its icon carry the count, the browser notifies (once allowed: the page
// offers it when a run that asks for resets starts), a sound plays if they turned it on, and R
// acknowledges the oldest reset or setup (after a confirmation). A banner that goes because someone
// else acknowledged it leaves a notice saying who did, and when, in local time.
import { api } from "./api.js";
import { h, keyed } from "./dom.js";
import { localTime, plural, when } from "./format.js";
import { subscribe, throttle } from "./live.js";
import { readingList, robotName, showReading, unreachableBanner } from "./robot.js";

const RESET_EVENTS = new Set(["reset_due", "reset_acknowledged", "run_status", "run_deleted", "poll"]);
const ROBOT_EVENTS = new Set(["robot_lost", "robot_back", "run_status", "run_deleted", "poll"]);
const BASE_TITLE = document.title;
const SOUND_KEY = "dbap.resetSound"; // "1": play a sound when a reset falls due
const OFFER_KEY = "dbap.notifyOffered"; // the notification offer was answered (or dismissed): asked once
let container = null;
let pending = []; // resets and setups, newest first
let down = []; // active runs whose robot does not answer
const links = new Map(); // run id -> its robot link (RunPublic.robot), kept fresh by robot_link events
let offerFor = null; // {runId, what}: the run whose start made the page offer notifications, while the offer shows
const announced = new Set();
const failures = new Map(); // reset id -> message of a failed acknowledgement
const mine = new Set(); // resets this tab acknowledged
// Resets this tab showed and another (a second tab, a colleague) handled: the banner goes, and this
// notice says who did it and when, until dismissed.
const handled = new Map(); // reset id -> the reset as the server has it now

const favicon = document.querySelector("link[rel~='icon']");
const BASE_ICON = favicon?.href;

/** The tab's icon with the count of what waits for the operator on it (the plain icon when nothing does). */
let badged = 0;
function badge(count) {
  if (!favicon || count === badged) return;
  badged = count;
  if (!count) {
    favicon.href = BASE_ICON;
    return;
  }
  const svg = "<svg xmlns='http://www.w3.org/2000/svg' viewBox='0 0 32 32'><rect width='32' height='32' rx='8' fill='#4f46e5'/>"
    + "<circle cx='21' cy='11' r='11' fill='#dc2626'/><text x='21' y='16' font-size='15' font-family='sans-serif' "
    + `font-weight='bold' fill='white' text-anchor='middle'>${Math.min(count, 9)}</text></svg>`;
  favicon.href = `data:image/svg+xml,${encodeURIComponent(svg)}`;
}

/** A short two-tone chime made with WebAudio (no sound file to load). */
function chime() {
  const Context = window.AudioContext ?? window.webkitAudioContext;
  if (!Context) return;
  const audio = new Context();
  [880, 660].forEach((hz, i) => {
    const tone = audio.createOscillator();
    const gain = audio.createGain();
    tone.frequency.value = hz;
    gain.gain.setValueAtTime(0.2, audio.currentTime + i * 0.25);
    gain.gain.exponentialRampToValueAtTime(0.001, audio.currentTime + i * 0.25 + 0.22);
    tone.connect(gain).connect(audio.destination);
    tone.start(audio.currentTime + i * 0.25);
    tone.stop(audio.currentTime + i * 0.25 + 0.25);
  });
  setTimeout(() => audio.close(), 1000);
}

/** Chime and notify once per thing that waits (`key`): a reset, a setup, a robot fault. */
function announce(key, runId, title, body) {
  if (announced.has(key)) return;
  announced.add(key);
  if (localStorage.getItem(SOUND_KEY) === "1") chime();
  if (!("Notification" in window) || Notification.permission !== "granted") return;
  const note = new Notification(title, { body, tag: `dbap-${key}`, requireInteraction: true });
  note.onclick = () => {
    window.focus();
    location.hash = `#/runs/${runId}`;
    note.close();
  };
}

function announceReset(reset) {
  if (reset.kind === "setup") {
    announce(`reset-${reset.id}`, reset.run_id, `Setup needed — run #${reset.run_id}`,
      `Set the scene to: ${reset.target_label}, then click "${ackText(reset)}".`);
  } else {
    announce(`reset-${reset.id}`, reset.run_id, `Reset needed — run #${reset.run_id}`,
      `After episode ${reset.episode}. Reset the scene, then click "Reset done".`);
  }
}

function announceDown(run) {
  announce(`robot-${run.robot_fault?.id ?? `run-${run.id}`}`, run.id, `Robot ${robotName(run)} unreachable — run #${run.id}`,
    "The run waits and reconnects by itself.");
}

/** The reset as the server has it now (who acknowledged it, when), or null. */
async function stored(reset) {
  const page = await api(`/runs/${reset.run_id}/resets?limit=100`).catch(() => null);
  return page?.items.find((r) => r.id === reset.id) ?? null;
}

async function acknowledge(reset, button) {
  button.disabled = true;
  button.textContent = "Acknowledging…";
  mine.add(reset.id);
  try {
    await api(`/runs/${reset.run_id}/resets/${reset.id}/ack`, { method: "POST" });
    failures.delete(reset.id);
  } catch (error) {
    mine.delete(reset.id);
    if (error.status === 409) handled.set(reset.id, (await stored(reset)) ?? { ...reset, status: "handled" });
    else failures.set(reset.id, error.message);
    button.disabled = false; // a banner kept as it was (the same error again) can be clicked again
    button.textContent = ackText(reset);
  }
  await refresh();
}

/** "reset after episode 2", "setup to slider open · cabinet closed" */
function subject(reset) {
  return reset.kind === "setup" ? `setup to ${reset.target_label}` : `reset after episode ${reset.episode}`;
}

function notice(reset) {
  const what = reset.status === "acknowledged"
    ? ["acknowledged by ", h("strong", { testid: "notice-by" }, reset.acknowledged_by), " at ",
      h("time", { datetime: reset.acknowledged_at, title: new Date(reset.acknowledged_at).toLocaleString(), testid: "notice-at" },
        localTime(reset.acknowledged_at))]
    : reset.status === "cancelled" ? ["cancelled: the run stopped"] : ["already handled elsewhere"];
  return h("section", { class: "reset-notice", role: "status", testid: "reset-notice", "data-reset-id": reset.id },
    h("p", {}, `Run #${reset.run_id}'s ${subject(reset)} was `, what, "."),
    h("button", { class: "btn btn-small", type: "button", testid: "dismiss-notice",
      onclick: () => { handled.delete(reset.id); render(); } }, "Dismiss"));
}

function answerOffer() {
  localStorage.setItem(OFFER_KEY, "1");
  offerFor = null;
  render();
}

/** The one-time offer to notify this device, made when a run that can ask for resets starts. */
function notificationOffer() {
  return h("section", { class: "reset-notice notify-offer", role: "status", testid: "notify-offer" },
    h("p", {}, `Run #${offerFor.runId} will ask for ${offerFor.what}. Be told even when this tab is not in front?`),
    h("div", { class: "reset-actions" },
      h("button", { class: "btn btn-small btn-primary", type: "button", testid: "notify-accept",
        onclick: async () => { await Notification.requestPermission(); answerOffer(); } }, "Notify me"),
      h("button", { class: "btn btn-small", type: "button", testid: "notify-dismiss", onclick: answerOffer }, "Not now")));
}

/** Offer notifications once (a run that asks for `what`, "human resets", just started), unless the
 *  browser already has the operator's answer or they dismissed the offer before. */
export function offerNotifications(runId, what = "human resets") {
  if (!("Notification" in window) || Notification.permission !== "default" || localStorage.getItem(OFFER_KEY)) return;
  offerFor = { runId, what };
  render();
}

function permissionButton() {
  if (!("Notification" in window) || Notification.permission !== "default") return null;
  return h("button", { class: "btn btn-ghost-light", type: "button", testid: "enable-notifications",
    onclick: async (e) => {
      await Notification.requestPermission();
      e.target.remove();
    } }, "Notify me on this device");
}

/** A simulated robot arranges its scene itself once the setup is acknowledged ("the button does it"). */
function ackText(reset) {
  if (reset.kind !== "setup") return "Reset done";
  return links.get(reset.run_id)?.simulated ? "Set it (simulation)" : "Scene is set";
}

function resetText(reset) {
  return [
    h("h2", {}, "Reset needed — ", h("a", { href: `#/runs/${reset.run_id}` }, `run #${reset.run_id}`), " is waiting for you"),
    h("p", {},
      h("strong", { testid: "reset-episode" }, `After episode ${reset.episode}`),
      ` (${plural(reset.episodes_since_last, "episode")} since the last reset, asked `, when(reset.requested_at),
      reset.reason && [", ", h("span", { testid: "reset-reason" }, reset.reason)], "). ",
      "Put every element back closed and the arm home, then click ", h("em", {}, "Reset done"), " (or press ", h("kbd", {}, "R"), ").")];
}

/** A setup: the goal state to set, the robot's own reading beside each element (patched in place by
 *  `patchReadings`), and why it is asked again when it is. */
function setupText(reset) {
  const reading = readingList("setup-reading");
  showReading(reading, links.get(reset.run_id), reset.target_state);
  const simulated = links.get(reset.run_id)?.simulated;
  return [
    h("h2", {}, "Set the scene to: ", h("span", { testid: "setup-target" }, reset.target_label), " — ",
      h("a", { href: `#/runs/${reset.run_id}` }, `run #${reset.run_id}`), " is waiting for you (evaluation)"),
    reset.reason && h("p", { class: "setup-reason" }, "Asked again: ", h("span", { testid: "setup-reason" }, reset.reason), "."),
    h("div", { class: "setup-reading" }, h("span", {}, "The robot reads:"), reading),
    h("p", {}, simulated
      ? ["This robot is simulated: ", h("em", {}, ackText(reset)), " arranges the scene itself (or press ", h("kbd", {}, "R"), ")."]
      : ["Put each element as asked, then click ", h("em", {}, ackText(reset)), " (or press ", h("kbd", {}, "R"),
        "); the run checks the robot's own reading and asks again if it differs."])];
}

function banner(reset) {
  const setup = reset.kind === "setup";
  const done = h("button", { class: "btn btn-reset", type: "button", testid: setup ? "setup-done" : "reset-done", title: "or press R",
    onclick: () => acknowledge(reset, done) }, ackText(reset));
  const attrs = { class: `reset-banner${setup ? " setup-banner" : ""}`, role: "alert", testid: setup ? "setup-banner" : "reset-banner",
    "data-run-id": reset.run_id, "data-reset-id": reset.id, "data-target-state": setup ? reset.target_state : null };
  return h("section", attrs,
    h("div", { class: "reset-icon", "aria-hidden": "true" }, "!"),
    h("div", { class: "reset-text" }, setup ? setupText(reset) : resetText(reset),
      failures.has(reset.id) && h("p", { class: "reset-error", testid: "reset-error" }, failures.get(reset.id))),
    h("div", { class: "reset-actions" }, done, permissionButton()));
}

/** The live reading of every setup banner of run `runId`, patched from its latest link. */
function patchReadings(runId) {
  for (const reset of pending.filter((r) => r.kind === "setup" && r.run_id === runId)) {
    const list = container.querySelector(`[data-reset-id="${reset.id}"] [data-testid="setup-reading"]`);
    if (list) showReading(list, links.get(runId), reset.target_state);
  }
}

/** "Reset needed", "Setup needed, Robot unreachable": what the tab's title says waits. */
function waiting() {
  return [pending.some((r) => r.kind !== "setup") && "Reset needed", pending.some((r) => r.kind === "setup") && "Setup needed",
    down.length > 0 && "Robot unreachable"].filter(Boolean).join(", ");
}

/** Each banner and notice is kept while what it shows is unchanged (its live reading aside), so the
 *  once-a-second robot link never rebuilds a button under the operator's pointer. */
function render() {
  const shown = new Set(pending.map((r) => r.id));
  const items = [...pending.map((reset) => ({ key: `reset-${reset.id}`, sign: [failures.get(reset.id), ackText(reset)], build: () => banner(reset) })),
    ...down.map((run) => ({ key: `robot-${run.id}`, sign: [run.status, run.robot_fault, robotName(run)], build: () => unreachableBanner(run) })),
    ...[...handled].filter(([id]) => !shown.has(id)).map(([id, r]) => ({ key: `notice-${id}`, sign: [r.status, r.acknowledged_at], build: () => notice(r) })),
    offerFor !== null && { key: "offer", sign: offerFor, build: notificationOffer }].filter(Boolean);
  keyed(container, items, (item) => item.key, (item) => item.sign, (item) => item.build());
  const count = pending.length + down.length;
  const title = count ? `(${count}) ${waiting()} · ${BASE_TITLE}` : BASE_TITLE;
  if (document.title !== title) document.title = title;
  document.body.classList.toggle("has-pending-reset", count > 0);
  badge(count);
}

/** Resets that left the banner without this tab acknowledging them: say who did, and when. */
async function noteGone(gone) {
  for (const reset of gone) {
    if (mine.has(reset.id) || handled.has(reset.id)) continue;
    const now = await stored(reset);
    if (now && now.status !== "pending") handled.set(reset.id, now);
  }
}

/** A setup's banner shows the robot's live reading: the link of each run with a setup, fetched once
 *  (robot_link events keep it fresh). */
async function fetchLinks(resets) {
  const runs = new Set(resets.filter((r) => r.kind === "setup" && !links.has(r.run_id)).map((r) => r.run_id));
  await Promise.all([...runs].map(async (id) => {
    const run = await api(`/runs/${id}`).catch(() => null);
    if (run?.robot && !links.has(id)) links.set(id, run.robot);
  }));
}

/** Refetch the pending resets and setups and redraw the banners (a banner whose content is unchanged stays). */
export async function refresh() {
  try {
    const page = await api("/resets?status=pending");
    const next = page.items;
    const ids = new Set(next.map((r) => r.id));
    const gone = pending.filter((r) => !ids.has(r.id));
    await fetchLinks(next);
    pending = next;
    for (const reset of pending) announceReset(reset);
    await noteGone(gone);
    render();
  } catch {
    // the connection indicator already tells the operator the server is unreachable
  }
}

/** Refetch the active runs whose robot does not answer: those waiting for it, and paused ones with an
 *  open fault (the run still waits for its robot once resumed). */
async function refreshRobots() {
  try {
    const pages = await Promise.all(["waiting_for_robot", "paused"].map((status) => api(`/runs?status=${status}&limit=100`)));
    down = pages.flatMap((page) => page.items).filter((run) => run.status === "waiting_for_robot" || run.robot_fault)
      .sort((a, b) => b.id - a.id);
    for (const run of down) announceDown(run);
    render();
  } catch {
    // as above
  }
}

/** A robot run's link, about once a second: its setup banners' readings follow in place. */
function linkChanged(event) {
  const simulated = links.get(event.run_id)?.simulated;
  links.set(event.run_id, event.robot);
  if (event.robot?.simulated !== simulated) render(); // the button's words change: "Set it (simulation)"
  patchReadings(event.run_id);
}

/** R (outside a text field) acknowledges the oldest pending reset or setup, once the operator confirms it. */
function shortcut(event) {
  if (event.key !== "r" && event.key !== "R") return;
  if (event.ctrlKey || event.metaKey || event.altKey || event.target.closest?.("input, textarea, select, [contenteditable]")) return;
  const reset = pending.at(-1); // the list is newest first
  const button = reset && container.querySelector(`[data-reset-id="${reset.id}"] .btn-reset`);
  if (!button || button.disabled) return;
  event.preventDefault();
  const question = reset.kind === "setup"
    ? `${ackText(reset)} for run #${reset.run_id}: ${reset.target_label}? The run checks the robot's own reading.`
    : `Reset done for run #${reset.run_id} after episode ${reset.episode}? Every element closed, the arm home?`;
  if (confirm(question)) acknowledge(reset, button);
}

/** The header's "Sound" box: a chime when a reset falls due, in every tab (kept in localStorage). */
function mountSoundToggle(box) {
  box.checked = localStorage.getItem(SOUND_KEY) === "1";
  box.addEventListener("change", () => localStorage.setItem(SOUND_KEY, box.checked ? "1" : "0"));
}

export function mountResetBanners(element, soundBox) {
  container = element;
  mountSoundToggle(soundBox);
  const soon = throttle(refresh, 300);
  const robotsSoon = throttle(refreshRobots, 1000); // run_status comes often: robots are checked at most once a second
  subscribe((event) => {
    if (RESET_EVENTS.has(event.type)) soon();
    if (ROBOT_EVENTS.has(event.type)) robotsSoon();
    if (event.type === "robot_link") linkChanged(event);
  });
  document.addEventListener("keydown", shortcut);
  refresh();
  refreshRobots();
}
