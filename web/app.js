// The operator's browser UI: a hash router over four views, the reset banners above them, the
// live connection and the operator-token dialog. Plain ES modules, no build step, no CDN.
import { api, onTokenRequired, operatorOf, operatorToken } from "./js/api.js";
import { h } from "./js/dom.js";
import { startTicking } from "./js/format.js";
import { onConnectionState, start, subscribe } from "./js/live.js";
import { mountSettings } from "./js/notifications.js";
import { mountResetBanners } from "./js/resets.js";
import { comparedIds, mountCompare } from "./js/views/compare.js";
import { mountNewRun } from "./js/views/newrun.js";
import { mountRun } from "./js/views/run.js";
import { mountRuns } from "./js/views/runs.js";

const ROUTES = [
  [/^#\/runs\/(\d+)$/, (root, m) => mountRun(root, { id: Number(m[1]) })],
  [/^#\/new$/, (root) => mountNewRun(root)],
  [/^#\/settings$/, (root) => mountSettings(root)],
  [/^#\/compare(\?.*)?$/, (root, m) => mountCompare(root, { ids: comparedIds(m[0]) })],
  [/^(#\/?(runs)?)?$/, (root) => mountRuns(root)],
];

const main = document.getElementById("main");
let current = null;

function route() {
  const hash = location.hash;
  const [pattern, mount] = ROUTES.find(([p]) => p.test(hash)) ?? [];
  for (const link of document.querySelectorAll("[data-nav]")) {
    link.classList.toggle("active", link.getAttribute("href") === (hash.startsWith("#/new") ? "#/new" : "#/runs"));
  }
  current?.close?.(); // a view's requests still under way must not draw over the next view
  if (!mount) {
    main.replaceChildren(h("div", { class: "empty" }, h("h2", {}, "Nothing here"), h("a", { class: "btn", href: "#/runs" }, "Back to runs")));
    current = null;
    return;
  }
  current = mount(main, hash.match(pattern));
  window.scrollTo(0, 0);
}

// The operator token: asked for once, kept in localStorage (every tab, until signed out), sent on every change.
const dialog = document.getElementById("token-dialog");
const tokenInput = document.getElementById("token-input");
const tokenReason = document.getElementById("token-reason");
const tokenButton = document.getElementById("token-button");

/** The header says who the token signs in ("signed in as NAME"), or that it is not valid. */
async function showTokenState() {
  const token = operatorToken.get();
  let operator = null;
  if (token) {
    try {
      operator = (await api("/me", { ask: false })).name;
    } catch (error) {
      if (error.status !== 401 && error.status !== 403) return; // server unreachable: keep what is shown
    }
  }
  if (token !== operatorToken.get()) return; // changed meanwhile: that change redraws
  tokenButton.textContent = !token ? "Sign in" : operator ? `signed in as ${operator}` : "token not valid";
  tokenButton.dataset.state = !token ? "none" : operator ? "valid" : "invalid";
}

/** A sign-in link (`#token=…`, printed by `dbap serve` for the local operator, as Jupyter does): the
 *  token is taken out of the address bar and the history at once and kept for this browser — at once
 *  when no one is signed in here, else only once the operator agrees: anyone can send a link, and
 *  it must not silently change who this browser signs in as. Inside a frame it does nothing (a
 *  page of another origin framing the dashboard; the server refuses framing too). */
function takeTokenFromUrl() {
  const match = location.hash.match(/^#token=([A-Za-z0-9_-]+)$/);
  if (!match || window.top !== window.self) return;
  history.replaceState(null, "", `${location.pathname}${location.search}`);
  const [offered, stored] = [match[1], operatorToken.get()];
  if (!stored) operatorToken.set(offered);
  else if (offered !== stored) askToSwitch(stored, offered);
}

/** "Sign in as B instead of A?", each named by the server; the stored token stays unless the operator says yes. */
async function askToSwitch(stored, offered) {
  const [now, next] = await Promise.all([operatorOf(stored), operatorOf(offered)]);
  if (!confirm(`Sign in as ${next ?? "a token this server does not know"} instead of ${now ?? "the token kept here"}?`)) return;
  operatorToken.set(offered);
  showTokenState();
}

function askForToken(reason) {
  tokenReason.textContent = reason ?? "Requests that change state carry this token. It is kept in this browser, for every tab, until you sign out.";
  tokenInput.value = operatorToken.get();
  dialog.showModal();
  tokenInput.focus();
  return new Promise((resolve) => {
    dialog.addEventListener("close", () => {
      if (dialog.returnValue === "save") operatorToken.set(tokenInput.value.trim());
      if (dialog.returnValue === "forget") operatorToken.set("");
      showTokenState();
      resolve(dialog.returnValue === "save" && Boolean(operatorToken.get()));
    }, { once: true });
  });
}

takeTokenFromUrl();
tokenButton.addEventListener("click", () => askForToken(null));
onTokenRequired(askForToken);
operatorToken.watch(showTokenState); // signed in or out in another tab
showTokenState();
startTicking();

const connection = document.getElementById("connection");
onConnectionState((state) => {
  connection.dataset.state = state;
  connection.textContent = { connecting: "connecting", live: "live", polling: "reconnecting…" }[state];
  connection.title = state === "live" ? "Updates stream from the server as they happen" : "The event stream is down; the page polls instead";
});

mountResetBanners(document.getElementById("reset-banners"), document.getElementById("reset-sound"));
subscribe((event) => current?.onEvent?.(event));
window.addEventListener("hashchange", () => { takeTokenFromUrl(); route(); }); // a sign-in link followed in an open tab too
route();
start();
