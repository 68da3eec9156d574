// The pending-reset banner ("a banner that cannot be missed"). It sits above every page,
// not only the run's own, because an operator watching another run must still be told that the
// robot is waiting for them. An operator who is not looking is told too: the tab's title and its
// icon carry the count, the browser notifies (once allowed: the page offers it when a run that asks
// for resets starts), a sound plays if they turned it on, and R acknowledges the reset (after a
// confirmation). A banner that goes because someone else acknowledged it leaves a notice saying who
// did, and when, in local time.
import { api } from "./api.js";
import { h } from "./dom.js";
import { plural, when } from "./format.js";
import { subscribe, throttle } from "./live.js";

const RESET_EVENTS = new Set(["reset_due", "reset_acknowledged", "run_status", "run_deleted", "poll"]);
const BASE_TITLE = document.title;
const SOUND_KEY = "dbap.resetSound"; // "1": play a sound when a reset falls due
const OFFER_KEY = "dbap.notifyOffered"; // the notification offer was answered (or dismissed): asked once
let container = null;
let pending = [];
let offerFor = null; // the run whose start made the page offer notifications, while the offer shows
const announced = new Set();
const failures = new Map(); // reset id -> message of a failed acknowledgement
const mine = new Set(); // resets this tab acknowledged
// Resets this tab showed and another (a second tab, a colleague) handled: the banner goes, and this
// notice says who did it and when, until dismissed.
const handled = new Map(); // reset id -> the reset as the server has it now

const favicon = document.querySelector("link[rel~='icon']");
const BASE_ICON = favicon?.href;

/** The tab's icon with the count of pending resets on it (the plain icon when there is none). */
function badge(count) {
  if (!favicon) return;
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

function announce(reset) {
  if (announced.has(reset.id)) return;
  announced.add(reset.id);
  if (localStorage.getItem(SOUND_KEY) === "1") chime();
  if (!("Notification" in window) || Notification.permission !== "granted") return;
  const note = new Notification(`Reset needed — run #${reset.run_id}`, {
    body: `After episode ${reset.episode}. Reset the scene, then click "Reset done".`,
    tag: `dbap-reset-${reset.id}`,
    requireInteraction: true,
  });
  note.onclick = () => {
    window.focus();
    location.hash = `#/runs/${reset.run_id}`;
    note.close();
  };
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
  }
  await refresh(true);
}

/** "09:31" in the operator's own time zone. */
function localTime(iso) {
  return new Date(iso).toLocaleTimeString([], { hour: "2-digit", minute: "2-digit" });
}

function notice(reset) {
  const what = reset.status === "acknowledged"
    ? ["acknowledged by ", h("strong", { testid: "notice-by" }, reset.acknowledged_by), " at ",
      h("time", { datetime: reset.acknowledged_at, title: new Date(reset.acknowledged_at).toLocaleString(), testid: "notice-at" },
        localTime(reset.acknowledged_at))]
    : reset.status === "cancelled" ? ["cancelled: the run stopped"] : ["already handled elsewhere"];
  return h("section", { class: "reset-notice", role: "status", testid: "reset-notice", "data-reset-id": reset.id },
    h("p", {}, `Run #${reset.run_id}'s reset after episode ${reset.episode} was `, what, "."),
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
    h("p", {}, `Run #${offerFor} will ask for human resets. Be told even when this tab is not in front?`),
    h("div", { class: "reset-actions" },
      h("button", { class: "btn btn-small btn-primary", type: "button", testid: "notify-accept",
        onclick: async () => { await Notification.requestPermission(); answerOffer(); } }, "Notify me"),
      h("button", { class: "btn btn-small", type: "button", testid: "notify-dismiss", onclick: answerOffer }, "Not now")));
}

/** Offer notifications once (a run that asks for resets just started), unless the browser already
 *  has the operator's answer or they dismissed the offer before. */
export function offerNotifications(runId) {
  if (!("Notification" in window) || Notification.permission !== "default" || localStorage.getItem(OFFER_KEY)) return;
  offerFor = runId;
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

function banner(reset) {
  const done = h("button", { class: "btn btn-reset", type: "button", testid: "reset-done", title: "or press R",
    onclick: () => acknowledge(reset, done) }, "Reset done");
  return h("section", { class: "reset-banner", role: "alert", testid: "reset-banner", "data-run-id": reset.run_id, "data-reset-id": reset.id },
    h("div", { class: "reset-icon", "aria-hidden": "true" }, "!"),
    h("div", { class: "reset-text" },
      h("h2", {}, "Reset needed — ", h("a", { href: `#/runs/${reset.run_id}` }, `run #${reset.run_id}`), " is waiting for you"),
      h("p", {},
        h("strong", { testid: "reset-episode" }, `After episode ${reset.episode}`),
        ` (${plural(reset.episodes_since_last, "episode")} since the last reset, asked `, when(reset.requested_at),
        reset.reason && [", ", h("span", { testid: "reset-reason" }, reset.reason)], "). ",
        "Put every element back closed and the arm home, then click ", h("em", {}, "Reset done"), " (or press ", h("kbd", {}, "R"), ")."),
      failures.has(reset.id) && h("p", { class: "reset-error", testid: "reset-error" }, failures.get(reset.id))),
    h("div", { class: "reset-actions" }, done, permissionButton()));
}

function render() {
  const shown = new Set(pending.map((r) => r.id));
  container.replaceChildren(...pending.map(banner), ...[...handled].filter(([id]) => !shown.has(id)).map(([, r]) => notice(r)),
    offerFor !== null ? notificationOffer() : "");
  document.title = pending.length ? `(${pending.length}) Reset needed · ${BASE_TITLE}` : BASE_TITLE;
  document.body.classList.toggle("has-pending-reset", pending.length > 0);
  badge(pending.length);
}

/** Resets that left the banner without this tab acknowledging them: say who did, and when. */
async function noteGone(gone) {
  for (const reset of gone) {
    if (mine.has(reset.id) || handled.has(reset.id)) continue;
    const now = await stored(reset);
    if (now && now.status !== "pending") handled.set(reset.id, now);
  }
}

/** Refetch the pending resets and redraw the banners (only when they changed, or `force`). */
export async function refresh(force = false) {
  try {
    const page = await api("/resets?status=pending");
    const next = page.items;
    const ids = new Set(next.map((r) => r.id));
    const gone = pending.filter((r) => !ids.has(r.id));
    const changed = gone.length > 0 || next.length !== pending.length;
    pending = next;
    for (const reset of pending) announce(reset);
    await noteGone(gone);
    if (changed || force || failures.size) render();
  } catch {
    // the connection indicator already tells the operator the server is unreachable
  }
}

/** R (outside a text field) acknowledges the oldest pending reset, once the operator confirms it. */
function shortcut(event) {
  if (event.key !== "r" && event.key !== "R") return;
  if (event.ctrlKey || event.metaKey || event.altKey || event.target.closest?.("input, textarea, select, [contenteditable]")) return;
  const reset = pending.at(-1); // the list is newest first
  const button = reset && container.querySelector(`[data-reset-id="${reset.id}"] [data-testid="reset-done"]`);
  if (!button || button.disabled) return;
  event.preventDefault();
  if (confirm(`Reset done for run #${reset.run_id} after episode ${reset.episode}? Every element closed, the arm home?`)) {
    acknowledge(reset, button);
  }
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
  subscribe((event) => RESET_EVENTS.has(event.type) && soon());
  document.addEventListener("keydown", shortcut);
  refresh();
}
