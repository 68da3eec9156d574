// The runs list: the history of practice runs, newest first, filterable by status; runs ticked in
// it are compared on one page (views/compare.js).
import { api, query } from "../api.js";
import { h, swap } from "../dom.js";
import { STATUSES, elapsedText, eta, percent, phaseText, statusPill, when } from "../format.js";
import { throttle } from "../live.js";
import { MAX_COMPARED } from "./compare.js";

const PAGE = 20;
const RUN_EVENTS = new Set(["run_status", "episode_ended", "reset_due", "reset_acknowledged", "evaluation", "run_deleted", "poll"]);

function row(run, picked, onPick) {
  const cfg = run.config;
  const open = () => (location.hash = `#/runs/${run.id}`);
  return h("tr", { class: "clickable", testid: "run-row", "data-run-id": run.id, onclick: open },
    h("td", { class: "pick", onclick: (e) => e.stopPropagation() }, h("input", {
      type: "checkbox", testid: "compare-pick", "aria-label": `compare run #${run.id}`, checked: picked.has(run.id),
      onchange: (e) => onPick(run.id, e.currentTarget.checked) })),
    h("td", { class: "num" }, h("a", { href: `#/runs/${run.id}`, onclick: (e) => e.stopPropagation() }, `#${run.id}`),
      run.name && h("div", { class: "run-name", testid: "run-name" }, run.name)),
    h("td", {}, statusPill(run.phase === "stopping" ? "stopping" : run.status),
      h("div", { class: "phase muted", testid: "run-phase" }, phaseText(run), phaseText(run) && eta(run) && " · ", eta(run))),
    h("td", {}, h("span", { class: "elements" }, cfg.elements.join(" · ")),
      cfg.robot && h("div", { class: "run-robot muted", testid: "run-robot", title: "practises on this robot" }, `on robot ${cfg.robot}`)),
    h("td", { class: "muted" }, `${cfg.preset} · ${cfg.selector.replaceAll("_", " ")}`),
    h("td", { class: "num" }, h("span", { testid: "run-episodes" }, run.episodes), h("span", { class: "muted" }, ` / ${cfg.episodes}`)),
    h("td", { class: "num", testid: "run-resets" }, run.human_resets),
    h("td", { class: "num" }, percent(run.success_rate)),
    h("td", { class: "muted" }, when(run.started_at ?? run.created_at),
      run.started_at && h("div", {}, elapsedText(run))));
}

function emptyState(status) {
  return h("div", { class: "empty", testid: "runs-empty" },
    h("div", { class: "empty-art", "aria-hidden": "true" }, "◇"),
    status
      ? h("p", {}, `No run is ${status.replaceAll("_", " ")}.`)
      : [h("h2", {}, "No practice runs yet"),
        h("p", {}, "Start a run: dbap pretrains on demonstrations, then practices on its own and calls you for a reset every few episodes."),
        h("a", { class: "btn btn-primary", href: "#/new" }, "Start your first run")]);
}

export function mountRuns(root) {
  const state = { status: "", offset: 0 };
  const filter = h("select", { testid: "status-filter", "aria-label": "filter by status",
    onchange: () => { state.status = filter.value; state.offset = 0; load(); } },
  h("option", { value: "" }, "All statuses"),
  STATUSES.map((st) => h("option", { value: st }, st.replaceAll("_", " "))));
  const body = h("div", { class: "card table-card" }, h("div", { class: "loading" }, "Loading runs…"));
  const picked = new Set(); // run ids ticked for comparison, kept across pages and refreshes
  const compare = h("button", { class: "btn", type: "button", testid: "compare-runs", disabled: true,
    title: `tick 2 to ${MAX_COMPARED} runs to compare them`,
    onclick: () => (location.hash = `#/compare?runs=${[...picked].sort((a, b) => a - b).join(",")}`) }, "Compare");
  const onPick = (id, on) => {
    if (on) picked.add(id); else picked.delete(id);
    compare.disabled = picked.size < 2 || picked.size > MAX_COMPARED;
    compare.textContent = picked.size ? `Compare ${picked.size}` : "Compare";
  };
  root.replaceChildren(
    h("div", { class: "page-head" },
      h("div", {}, h("h1", {}, "Practice runs"), h("p", { class: "subtitle" }, "Every run this server has kept, newest first.")),
      h("div", { class: "head-actions" }, filter, compare, h("a", { class: "btn btn-primary", href: "#/new", testid: "new-run-link" }, "New run"))),
    body);

  async function load() {
    let page;
    try {
      page = await api(`/runs${query({ status: state.status, limit: PAGE, offset: state.offset })}`);
    } catch (error) {
      swap(body, { error: error.message }, () => h("div", { class: "error-box" }, error.message));
      return;
    }
    if (page.items.length === 0 && state.offset > 0) {
      state.offset = Math.max(0, state.offset - PAGE);
      return load();
    }
    swap(body, { ...page, ...state }, () => page.items.length === 0 ? emptyState(state.status) : h("div", {},
      h("div", { class: "table-scroll" }, h("table", { testid: "runs-table" },
        h("thead", {}, h("tr", {}, h("th", { class: "pick", title: "compare" }, "⇆"), ["Run", "Status", "Elements", "Preset · selector", "Episodes", "Human resets", "Success", "Started"]
          .map((t) => h("th", {}, t)))),
        h("tbody", {}, page.items.map((run) => row(run, picked, onPick))))),
      pager(page.total)));
  }

  function pager(total) {
    const last = Math.min(total, state.offset + PAGE);
    const go = (offset) => () => { state.offset = offset; load(); };
    return h("div", { class: "pager", testid: "pager" },
      h("span", { class: "muted" }, `${state.offset + 1}–${last} of ${total}`),
      h("button", { class: "btn btn-small", type: "button", disabled: state.offset === 0, onclick: go(Math.max(0, state.offset - PAGE)) }, "← Newer"),
      h("button", { class: "btn btn-small", type: "button", disabled: last >= total, onclick: go(state.offset + PAGE), testid: "next-page" }, "Older →"));
  }

  load();
  const soon = throttle(load, 1000);
  return { onEvent: (event) => RUN_EVENTS.has(event.type) && soon() };
}
