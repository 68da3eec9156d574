// The operator's browser UI: a hash router over four views, the reset banners above them, the
// live connection and the operator-token dialog. Plain ES modules, no build step, no CDN.
import { onTokenRequired, operatorToken } from "./js/api.js";
import { h } from "./js/dom.js";
import { onConnectionState, start, subscribe } from "./js/live.js";
import { mountResetBanners } from "./js/resets.js";
import { comparedIds, mountCompare } from "./js/views/compare.js";
import { mountNewRun } from "./js/views/newrun.js";
import { mountRun } from "./js/views/run.js";
import { mountRuns } from "./js/views/runs.js";

const ROUTES = [
  [/^#\/runs\/(\d+)$/, (root, m) => mountRun(root, { id: Number(m[1]) })],
  [/^#\/new$/, (root) => mountNewRun(root)],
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
  if (!mount) {
    main.replaceChildren(h("div", { class: "empty" }, h("h2", {}, "Nothing here"), h("a", { class: "btn", href: "#/runs" }, "Back to runs")));
    current = null;
    return;
  }
  current = mount(main, hash.match(pattern));
  window.scrollTo(0, 0);
}

// The operator token: asked for once, kept in sessionStorage, sent on every change.
const dialog = document.getElementById("token-dialog");
const tokenInput = document.getElementById("token-input");
const tokenReason = document.getElementById("token-reason");
const tokenButton = document.getElementById("token-button");

function showTokenState() {
  const set = Boolean(operatorToken.get());
  tokenButton.textContent = set ? "Operator token ✓" : "Operator token";
  tokenButton.classList.toggle("token-set", set);
}

function askForToken(reason) {
  tokenReason.textContent = reason ?? "Requests that change state carry this token. It is kept for this browser tab only.";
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

tokenButton.addEventListener("click", () => askForToken(null));
onTokenRequired(askForToken);
showTokenState();

const connection = document.getElementById("connection");
onConnectionState((state) => {
  connection.dataset.state = state;
  connection.textContent = { connecting: "connecting", live: "live", polling: "reconnecting…" }[state];
  connection.title = state === "live" ? "Updates stream from the server as they happen" : "The event stream is down; the page polls instead";
});

mountResetBanners(document.getElementById("reset-banners"));
subscribe((event) => current?.onEvent?.(event));
window.addEventListener("hashchange", route);
route();
start();
