// One run's page: live status, controls, the entropy and success curves, the task graph, the
// long-horizon query and the episodes table. Every part refetches on the events that touch it.
import { api, query } from "../api.js";
import { h, swap } from "../dom.js";
import { taskGraph } from "../graph.js";
import { ACTIVE, goalLabel, number, percent, plural, statusPill, when } from "../format.js";
import { throttle } from "../live.js";
import { lineChart } from "../plots.js";
import { queryPanel } from "./query.js";

const EPISODES_PAGE = 15;
const ACTIONS = {
  queued: ["stop"],
  running: ["pause", "stop"],
  waiting_for_reset: ["pause", "stop"],
  paused: ["resume", "stop"],
  interrupted: ["resume", "delete"],
  stopped: ["delete"],
  finished: ["delete"],
  failed: ["delete"],
};
const ACTION_TEXT = { pause: "Pause", resume: "Resume", stop: "Stop", delete: "Delete" };

let serverInfo = null; // GET /api/info, fetched once per page load

async function viserUrl() {
  serverInfo ??= await api("/info").catch(() => ({ viser: false }));
  if (!serverInfo.viser) return null;
  return serverInfo.viser_url;
}

function card(title, testid, ...children) {
  return h("section", { class: "card", testid }, h("h2", { class: "card-title" }, title), ...children);
}

function stat(label, value, testid, sub) {
  return h("div", { class: "stat" }, h("div", { class: "stat-label" }, label),
    h("div", { class: "stat-value", testid }, value), sub && h("div", { class: "stat-sub" }, sub));
}

/** When the run asks for a human reset (RunConfig.reset_policy). */
function resetSchedule(cfg) {
  return cfg.reset_policy === "on_demand" ? "resets on demand" : `reset every ${cfg.reset_every}`;
}

function configChips(cfg) {
  return h("ul", { class: "chips", testid: "run-config" },
    [cfg.elements.join(" · "), resetSchedule(cfg), `${cfg.episodes} episodes`, `seed ${cfg.seed}`,
      cfg.preset, cfg.selector.replaceAll("_", " "), cfg.graph_weights === "learned" && "learned graph",
      cfg.auto_reset ? "auto reset" : "human resets",
      cfg.dataset && `demos: ${cfg.dataset}`].filter(Boolean).map((t) => h("li", {}, t)));
}

function progress(run) {
  const building = run.progress && run.episodes === 0 && ACTIVE.has(run.status);
  const [done, total, text] = building
    ? [run.progress.done, run.progress.total, run.progress.phase === "demos" ? "Generating demonstrations" : "Pretraining on demonstrations"]
    : [run.episodes, run.config.episodes, "Practice episodes"];
  const share = total ? Math.min(1, done / total) : 0;
  return h("div", { class: "progress-wrap", testid: "run-progress" },
    h("div", { class: "progress-text" }, h("span", {}, text), h("span", { class: "muted" }, `${done} / ${total}`)),
    h("div", { class: "progress" }, h("div", { class: `progress-bar ${building ? "building" : ""}`, style: `width:${(share * 100).toFixed(1)}%` })));
}

function stats(run, maxEntropy, lastEntropy) {
  return h("div", { class: "stats" },
    stat("Episodes", run.episodes, "stat-episodes", `of ${run.config.episodes}`),
    stat("Human resets", run.human_resets, "stat-resets", run.config.auto_reset ? "acknowledged automatically" : run.config.reset_policy === "on_demand" ? "when practice is stuck" : `every ${run.config.reset_every} episodes`),
    stat("Current state", goalLabel(run, run.current_state), "stat-state",
      run.commanded_goal !== null && run.commanded_goal !== undefined ? `commanded: ${goalLabel(run, run.commanded_goal)}` : null),
    stat("Practice entropy", lastEntropy === null ? "—" : `${number(lastEntropy)} bits`, "stat-entropy", `max ${number(maxEntropy)} bits`),
    stat("Long-horizon success", percent(run.success_rate), "stat-success", run.path_length !== null && run.path_length !== undefined ? `mean path ${number(run.path_length, 1)}` : "no evaluation yet"));
}

/** The API lists episodes oldest first; page p of the newest-first table is this slice of it. */
function newestFirst(total, p) {
  const end = Math.max(0, total - p * EPISODES_PAGE);
  const offset = Math.max(0, end - EPISODES_PAGE);
  return { offset, limit: Math.max(1, end - offset) };
}

function episodeRow(run, e) {
  return h("tr", { testid: "episode-row" },
    h("td", { class: "num" }, e.index),
    h("td", {}, goalLabel(run, e.commanded_goal)),
    h("td", { class: "muted" }, goalLabel(run, e.start_state)),
    h("td", {}, goalLabel(run, e.end_state)),
    h("td", {}, h("span", { class: e.reached ? "yes" : "no" }, e.reached ? "✓ reached" : "✗ missed")),
    h("td", { class: "num" }, number(e.ret)),
    h("td", { class: "num" }, e.steps),
    h("td", { class: "num" }, number(e.entropy)));
}

export function mountRun(root, { id }) {
  const view = { run: null, path: [], episodesPage: 0, graph: null, density: null };
  const parts = Object.fromEntries(["head", "banner", "progress", "stats", "entropy", "success", "graph", "episodes"]
    .map((name) => [name, h("div", { class: `part part-${name}` })]));
  const queryHost = h("div", {});
  root.replaceChildren(h("div", { class: "loading" }, "Loading run…"));

  function layout() {
    root.replaceChildren(
      parts.head, parts.banner, parts.progress, parts.stats,
      h("div", { class: "grid-2" },
        card("Practice entropy", "entropy-card", h("p", { class: "card-sub" }, "Entropy of the goal-state visit density ρ after each episode; the dashed line is a uniform density."), parts.entropy),
        card("Long-horizon success", "success-card", h("p", { class: "card-sub" }, "Success rate over all inverted-goal tasks at each evaluation."), parts.success)),
      h("div", { class: "grid-graph" },
        card("Task graph", "graph-card", h("p", { class: "card-sub" }, "Goal states and the transitions seen between them; width grows with the count (demos · practice)."), parts.graph,
          h("div", { class: "legend" },
            h("span", { class: "lg lg-demo" }, "demos only"), h("span", { class: "lg lg-practice" }, "practised"),
            h("span", { class: "lg lg-planned" }, "planned / executed"), h("span", { class: "lg lg-off" }, "not planned on"), h("span", { class: "lg lg-current" }, "now"), h("span", { class: "lg lg-commanded" }, "commanded goal"))),
        card("Long-horizon query", "query-card", queryHost)),
      card("Episodes", "episodes-card", parts.episodes));
  }

  function drawHead(run) {
    const stopping = run.stop_requested && ACTIVE.has(run.status);  // the worker ends within seconds
    swap(parts.head, [run.status, run.error, stopping], () => h("div", { class: "page-head" },
      h("div", {},
        h("a", { class: "crumb", href: "#/runs" }, "← Runs"),
        h("h1", {}, `Run #${run.id} `, statusPill(stopping ? "stopping" : run.status)),
        h("p", { class: "subtitle" }, run.started_at ? ["Started ", when(run.started_at)] : ["Created ", when(run.created_at)],
          run.finished_at ? [" · ended ", when(run.finished_at)] : null),
        configChips(run.config)),
      h("div", { class: "head-actions", testid: "run-actions" },
        actionError, viserLink,
        (stopping ? [] : ACTIONS[run.status] ?? []).map((action) => h("button", {
          class: `btn ${action === "stop" || action === "delete" ? "btn-danger" : ""}`, type: "button", testid: `action-${action}`,
          onclick: (e) => act(action, e.currentTarget) }, ACTION_TEXT[action])))));
    swap(parts.banner, [run.status, run.error], () => run.error
      ? h("div", { class: "error-box", testid: "run-error" }, h("strong", {}, run.status === "failed" ? "The run failed: " : "Note: "), run.error)
      : run.status === "interrupted"
        ? h("div", { class: "info-box" }, "The server stopped while this run was active. Resume continues it from its last checkpoint.")
        : "");
  }

  const actionError = h("span", { class: "error-text", testid: "action-error", role: "status" });
  const viserLink = h("a", { class: "btn btn-ghost", target: "_blank", rel: "noopener", testid: "viser-link", hidden: true }, "3D view ↗");
  viserUrl().then((url) => {
    if (url) {
      viserLink.href = `/api/runs/${id}/view`;  // selects this run in viser's picker, then redirects to it
      viserLink.hidden = false;
    }
  });

  async function act(action, button) {
    if (action === "delete" && !confirm(`Delete run #${id} and its whole history?`)) return;
    button.disabled = true;
    actionError.textContent = "";
    try {
      if (action === "delete") {
        await api(`/runs/${id}`, { method: "DELETE" });
        location.hash = "#/runs";
        return;
      }
      await api(`/runs/${id}/${action}`, { method: "POST" });
    } catch (error) {
      actionError.textContent = error.message;
    }
    button.disabled = false;
    load();
  }

  function drawGraph() {
    const run = view.run;
    if (!run || !view.graph) return;
    const density = view.density?.density ?? [];
    swap(parts.graph, [view.graph, density, run.current_state, run.commanded_goal, view.path, run.goal_labels],
      () => taskGraph(run, view.graph.edges, density, view.path));
  }

  function drawPlots(evaluations) {
    const run = view.run;
    const { max_entropy: maxEntropy, n_goals: n, episodes, entropy } = view.density;
    swap(parts.entropy, [episodes.length, episodes.at(-1), maxEntropy], () => lineChart({
      points: episodes.map((episode, i) => ({ x: episode, y: entropy[i] })), yMax: Math.max(maxEntropy, 0.5) * 1.08,
      reference: { y: maxEntropy, label: `max log₂ ${n} = ${number(maxEntropy)} bits` },
      format: (v) => v.toFixed(1), xLabel: "episode", testid: "entropy-plot",
      empty: "The curve starts with the first practice episode." }));
    swap(parts.success, evaluations.map((e) => [e.episode, e.success_rate]), () => lineChart({
      points: evaluations.map((e) => ({ x: e.episode, y: e.success_rate })), yMax: 1.05, markers: true,
      format: (v) => `${Math.round(v * 100)}%`, xLabel: "episode", testid: "success-plot",
      empty: "No evaluation yet: the loop evaluates every few episodes." }));
    swap(parts.stats, [run.episodes, run.human_resets, run.current_state, run.commanded_goal, run.success_rate, run.path_length, entropy.at(-1), run.goal_labels],
      () => stats(run, maxEntropy, entropy.at(-1) ?? null));
  }

  function drawEpisodes(page, offset) {
    const run = view.run;
    swap(parts.episodes, [page, offset, run.goal_labels, ACTIVE.has(run.status)], () => {
      if (!page.items.length) return h("div", { class: "empty small", testid: "episodes-empty" },
        ACTIVE.has(run.status) ? "No episode yet — the run is preparing (demonstrations, then pretraining)." : "This run has no practice episode.");
      const first = page.total - offset - page.items.length + 1; // rank of the newest shown, 1 = latest
      const go = (p) => () => { view.episodesPage = p; load(); };
      return h("div", {},
        h("div", { class: "table-scroll" }, h("table", { testid: "episodes-table" },
          h("thead", {}, h("tr", {}, ["#", "Commanded goal", "Start", "End", "Outcome", "Return", "Steps", "Entropy"].map((t) => h("th", {}, t)))),
          h("tbody", {}, [...page.items].reverse().map((e) => episodeRow(run, e))))),
        h("div", { class: "pager" },
          h("span", { class: "muted" }, `${first}–${first + page.items.length - 1} of ${plural(page.total, "episode")}, newest first`),
          h("button", { class: "btn btn-small", type: "button", disabled: view.episodesPage === 0, onclick: go(view.episodesPage - 1) }, "← Newer"),
          h("button", { class: "btn btn-small", type: "button", disabled: offset === 0, onclick: go(view.episodesPage + 1) }, "Older →")));
    });
  }

  async function load() {
    let run;
    let graph;
    try {
      [run, graph] = await Promise.all([api(`/runs/${id}`), api(`/runs/${id}/graph`)]);
    } catch (error) {
      root.replaceChildren(h("div", { class: "empty", testid: "run-missing" }, h("h2", {}, error.status === 404 ? `There is no run #${id}` : "Cannot load this run"),
        h("p", {}, error.message), h("a", { class: "btn", href: "#/runs" }, "Back to runs")));
      view.run = null;
      return;
    }
    const labels = graph.nodes.map((node) => node.label);
    run.goal_labels = labels.every(Boolean) ? labels : null;
    const first = view.run === null;
    view.run = run;
    view.graph = graph;
    if (first) layout();
    drawHead(run);
    swap(queryHost, [run.goal_labels, run.config.elements], () => queryPanel(() => view.run, (path) => { view.path = path; drawGraph(); }));
    swap(parts.progress, [run.status, run.episodes, run.progress], () => progress(run));
    drawGraph();
    const slice = newestFirst(run.episodes, view.episodesPage);
    const [episodes, density, evaluations] = await Promise.all([
      api(`/runs/${id}/episodes${query(slice)}`),
      api(`/runs/${id}/density`), api(`/runs/${id}/evaluations?limit=1000`)]).catch(() => []);
    if (!episodes) return;
    view.density = density;
    drawPlots(evaluations.items);
    drawGraph();
    drawEpisodes(episodes, slice.offset);
  }

  load();
  const soon = throttle(load, 600);
  // run_status events carry the run itself (its id is `id`); the others name it as `run_id`.
  const concerns = (event) => event.type === "poll" || (event.type === "run_status" ? event.id : event.run_id) === id;
  return { onEvent: (event) => concerns(event) && soon() };
}
