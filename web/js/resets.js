// The pending-reset banner ("a banner that cannot be missed"). It sits above every page,
// not only the run's own, because an operator watching another run must still be told that the
// robot is waiting for them; it also notifies through the browser and marks the tab title.
import { api } from "./api.js";
import { h } from "./dom.js";
import { plural, when } from "./format.js";
import { subscribe, throttle } from "./live.js";

const RESET_EVENTS = new Set(["reset_due", "reset_acknowledged", "run_status", "run_deleted", "poll"]);
const BASE_TITLE = document.title;
let container = null;
let pending = [];
const announced = new Set();
const failures = new Map(); // reset id -> message of a failed acknowledgement
// Resets this tab tried to acknowledge and another (a second tab, a colleague) already had: the
// banner goes, and this notice says who did it and when, until dismissed.
const handled = new Map(); // reset id -> {reset, message}

function notify(reset) {
  if (announced.has(reset.id)) return;
  announced.add(reset.id);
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

async function acknowledge(reset, button) {
  button.disabled = true;
  button.textContent = "Acknowledging…";
  try {
    await api(`/runs/${reset.run_id}/resets/${reset.id}/ack`, { method: "POST" });
    failures.delete(reset.id);
  } catch (error) {
    if (error.status === 409) handled.set(reset.id, { reset, message: error.message });
    else failures.set(reset.id, error.message);
  }
  await refresh(true);
}

function notice({ reset, message }) {
  return h("section", { class: "reset-notice", role: "status", testid: "reset-notice", "data-reset-id": reset.id },
    h("p", {}, h("strong", {}, `Run #${reset.run_id}'s reset after episode ${reset.episode} was already handled: `), message),
    h("button", { class: "btn btn-small", type: "button", testid: "dismiss-notice",
      onclick: () => { handled.delete(reset.id); render(); } }, "Dismiss"));
}

function notificationOffer() {
  if (!("Notification" in window) || Notification.permission !== "default") return null;
  return h("button", { class: "btn btn-ghost-light", type: "button", testid: "enable-notifications",
    onclick: async (e) => {
      await Notification.requestPermission();
      e.target.remove();
    } }, "Notify me on this device");
}

function banner(reset) {
  const done = h("button", { class: "btn btn-reset", type: "button", testid: "reset-done",
    onclick: () => acknowledge(reset, done) }, "Reset done");
  return h("section", { class: "reset-banner", role: "alert", testid: "reset-banner", "data-run-id": reset.run_id, "data-reset-id": reset.id },
    h("div", { class: "reset-icon", "aria-hidden": "true" }, "!"),
    h("div", { class: "reset-text" },
      h("h2", {}, "Reset needed — ", h("a", { href: `#/runs/${reset.run_id}` }, `run #${reset.run_id}`), " is waiting for you"),
      h("p", {},
        h("strong", { testid: "reset-episode" }, `After episode ${reset.episode}`),
        ` (${plural(reset.episodes_since_last, "episode")} since the last reset, asked `, when(reset.requested_at),
        reset.reason && [", ", h("span", { testid: "reset-reason" }, reset.reason)], "). ",
        "Put every element back closed and the arm home, then click ", h("em", {}, "Reset done"), "."),
      failures.has(reset.id) && h("p", { class: "reset-error", testid: "reset-error" }, failures.get(reset.id))),
    h("div", { class: "reset-actions" }, done, notificationOffer()));
}

function render() {
  const shown = new Set(pending.map((r) => r.id));
  container.replaceChildren(...pending.map(banner), ...[...handled].filter(([id]) => !shown.has(id)).map(([, n]) => notice(n)));
  document.title = pending.length ? `(${pending.length}) Reset needed · ${BASE_TITLE}` : BASE_TITLE;
  document.body.classList.toggle("has-pending-reset", pending.length > 0);
}

/** Refetch the pending resets and redraw the banners (only when they changed, or `force`). */
export async function refresh(force = false) {
  try {
    const page = await api("/resets?status=pending");
    const next = page.items;
    const changed = JSON.stringify(next.map((r) => r.id)) !== JSON.stringify(pending.map((r) => r.id));
    pending = next;
    for (const reset of pending) notify(reset);
    if (changed || force || failures.size) render();
  } catch {
    // the connection indicator already tells the operator the server is unreachable
  }
}

export function mountResetBanners(element) {
  container = element;
  const soon = throttle(refresh, 300);
  subscribe((event) => RESET_EVENTS.has(event.type) && soon());
  refresh();
}
