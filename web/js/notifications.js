// The settings page (#/settings): where notifications go (DBAP_NOTIFY's apprise URLs and the
// DBAP_NOTIFY_URL webhook, every secret masked by the server), what is sent, each channel's latest
// delivery, and a button that sends a test (it needs the operator token). Self-contained: it uses
// only the REST client and the DOM helpers, so the views can change around it.
import { api } from "./api.js";
import { h } from "./dom.js";

const EVENT_WORDS = {
  reset_due: "a reset or setup a person must do (runs without auto_reset)",
  robot_lost: "the robot stops answering",
  run_failed: "a run fails",
  run_stuck: "a running run shows nothing new for a while",
  reset_acknowledged: "a reset is acknowledged",
  robot_back: "the robot answers again",
  run_finished: "a run finishes",
  auto_resets: "the resets of auto_reset runs too",
};

function lastDelivery(last) {
  if (!last) return h("span", { class: "muted" }, "nothing sent yet");
  const what = `${last.event} at ${last.at.slice(11, 19)} UTC`;
  return last.delivered
    ? h("span", { "data-state": "delivered" }, `delivered: ${what} (${last.took_s.toFixed(1)} s)`)
    : h("span", { class: "error", "data-state": "failed" }, `not delivered: ${what}: ${last.reason}`);
}

function channelList(shown) {
  if (!shown.channels.length) {
    return h("div", { class: "empty", testid: "notify-none" },
      h("p", {}, "No notifications are set. To get reset alerts on a phone, install the ntfy app, subscribe to a topic only you know, and start the server with"),
      h("pre", {}, "DBAP_NOTIFY=ntfy://YOUR-TOPIC dbap serve"),
      h("p", { class: "muted" }, "Any apprise URL works (tgram://, slack://, discord://, mailto://, matrix://, json://, ...); several, separated by spaces. DBAP_NOTIFY_URL posts JSON to a webhook of your own."));
  }
  return h("div", { class: "table-scroll" }, h("table", { class: "table", testid: "notify-channels" },
    h("thead", {}, h("tr", {}, h("th", {}, "Service"), h("th", {}, "URL (masked)"), h("th", {}, "Set by"), h("th", {}, "Latest"))),
    h("tbody", {}, shown.channels.map((c) => h("tr", { testid: "notify-channel" },
      h("td", {}, c.service), h("td", {}, h("code", {}, c.url)), h("td", {}, c.source), h("td", {}, lastDelivery(c.last)))))));
}

/** Mount the settings page into `root`; returns {close}. */
export function mountSettings(root) {
  let closed = false;
  const body = h("div", {}, h("p", { class: "muted" }, "Loading…"));
  const status = h("p", { class: "muted", testid: "notify-status", "aria-live": "polite" });
  const testButton = h("button", { class: "btn", type: "button", testid: "notify-test" }, "Send a test");
  root.replaceChildren(h("section", { class: "card" },
    h("h2", {}, "Notifications"), body, h("div", { class: "form-actions" }, testButton), status));

  function draw(shown) {
    if (closed) return;
    testButton.disabled = !shown.channels.length;
    body.replaceChildren(channelList(shown),
      h("h3", {}, "Sent"),
      h("ul", { testid: "notify-events" }, shown.events.map((e) => h("li", {}, `${EVENT_WORDS[e] ?? e} (${e})`))),
      h("p", { class: "muted" }, `Each delivery gives up after ${shown.deadline_s} s, retries included; it is tried again only when it surely did not arrive. ` +
        `Set DBAP_NOTIFY_EVENTS to choose (${shown.known_events.join(", ")}). Delivered since start: ${shown.sent}, failed: ${shown.failed}.`));
  }

  async function load() {
    try {
      draw(await api("/notifications"));
    } catch (error) {
      if (!closed) body.replaceChildren(h("p", { class: "error" }, error.message));
    }
  }

  testButton.addEventListener("click", async () => {
    testButton.disabled = true;
    status.textContent = "Sending a test to every channel…";
    try {
      const shown = await api("/notifications/test", { method: "POST" });
      draw(shown);
      const failed = shown.channels.filter((c) => !c.last?.delivered);
      status.textContent = failed.length ? `${failed.length} of ${shown.channels.length} did not get it (see Latest).`
        : `Delivered to all ${shown.channels.length}.`;
    } catch (error) {
      status.textContent = error.message;
    } finally {
      testButton.disabled = false;
    }
  });
  load();
  return { close: () => { closed = true; } };
}
