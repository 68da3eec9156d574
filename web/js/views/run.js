// One run's page: live status, controls, the entropy and success curves, the task graph, the
// long-horizon query, a robot run's link and faults, and the episodes table (flag, note, replay in
// viser). Every part refetches on the events that touch it; the robot's link, which comes once a
// second, is patched in place.
import { api, query, readUrl } from "../api.js";
import { h, swap } from "../dom.js";
import { taskGraph } from "../graph.js";
import { ACTIVE, counting, elapsedText, eta, goalLabel, number, percent, phaseText, plural, statusPill, when } from "../format.js";
import { throttle } from "../live.js";
import { lineChart } from "../plots.js";
import { faultsTable, robotPanel } from "../robot.js";
import { queryPanel } from "./query.js";

const EPISODES_PAGE = 15;
const RESETS_PAGE = 10;
const SMOKE_NOTE = "its networks and data are tiny and it trains for seconds, so its policy does not learn: "
  + "missed episodes and a flat entropy are expected. Use the quick preset to see the robot learn.";
const ACTIONS = {
  queued: ["stop"],
  running: ["pause", "stop"],
  waiting_for_reset: ["pause", "stop"],
  waiting_for_robot: ["pause", "stop"],
  paused: ["resume", "stop"],
  interrupted: ["resume", "delete"],
  stopped: ["delete"],
  finished: ["delete"],
  failed: ["resume", "delete"], // from its last checkpoint; 409 says so when it has none
};
const ACTION_TEXT = { pause: "Pause", resume: "Resume", stop: "Stop", delete: "Delete" };
// What the actions that cannot be undone ask first (a click that landed by mistake, or a decoy's).
const ACTION_CONFIRM = {
  stop: (id) => `Stop run #${id}? A stopped run cannot be resumed.`,
  delete: (id) => `Delete run #${id} and its whole history?`,
};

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
      cfg.robot && `robot: ${cfg.robot}`, cfg.robot && cfg.auto_setup && "auto setup",
      cfg.dataset && `demos: ${cfg.dataset}`].filter(Boolean).map((t) => h("li", {}, t)));
}

const PHASE_BAR = {
  demos: "Generating demonstrations", pretraining: "Pretraining on demonstrations", evaluating: "Evaluating the long-horizon tasks",
};

/** The current phase's bar (demos, pretraining, evaluation; while paused or waiting, the phase it
 *  was in), else the practice episodes'; with the run's elapsed time (standing still while paused,
 *  "took …" once ended) and the phase's estimate, both ticking. */
function progress(run) {
  const p = run.phase_progress;
  const phase = p?.phase ?? run.phase;
  const building = Boolean(PHASE_BAR[phase] && p);
  const [done, total, bar] = building ? [p.done, p.total, PHASE_BAR[phase]] : [run.episodes, run.config.episodes, "Practice episodes"];
  const text = run.status === "paused" ? `Paused · ${bar}` : bar;
  const share = total ? Math.min(1, done / total) : 0;
  const time = elapsedText(run);
  return h("div", { class: "progress-wrap", testid: "run-progress" },
    h("div", { class: "progress-text" }, h("span", { testid: "progress-label" }, text),
      h("span", { class: "muted" }, `${done} / ${total}`, time && [" · ", time], eta(run) && [" · ", eta(run)])),
    h("div", { class: "progress" }, h("div", { class: `progress-bar ${building ? "building" : ""}`, style: `width:${(share * 100).toFixed(1)}%` })));
}

/** Why a reset was asked; a setup (a robot run's evaluation) says which scene, and why it was asked again. */
function resetWhy(r) {
  if (r.kind !== "setup") return r.reason ?? "—";
  return `setup: ${r.target_label ?? `state ${r.target_state}`}${r.reason ? ` (${r.reason})` : ""}`;
}

function resetRow(r) {
  // a pending reset's wait counts on until the operator acknowledges it
  const waited = r.waited_s === null || r.waited_s === undefined ? "—" : counting(r.waited_s, r.status === "pending");
  return h("tr", { testid: "reset-row", "data-kind": r.kind },
    h("td", { class: "num" }, r.number),
    h("td", { class: "num" }, r.episode),
    h("td", { class: "muted" }, resetWhy(r)),
    h("td", {}, when(r.requested_at)),
    h("td", { testid: "reset-by" }, r.status === "acknowledged" ? r.acknowledged_by : h("span", { class: `pill pill-${r.status}` }, r.status)),
    h("td", {}, when(r.acknowledged_at)),
    h("td", { class: "num", testid: "reset-waited" }, waited));
}

/** Who may query the policy: a run that has one (practising, or paused or ended after it practised). */
function hasPolicy(run) {
  return ["practising", "evaluating", "waiting_for_reset"].includes(run.phase) || run.episodes > 0;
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

/** One episode. `mark` PATCHes its flag or note; `replay` is the viser link (null: no 3D view). */
function episodeRow(run, e, mark, replay) {
  return h("tr", { testid: "episode-row", "data-episode": e.index },
    h("td", {}, h("button", { class: "flag", type: "button", testid: "episode-flag", "aria-pressed": String(e.flagged),
      title: e.flagged ? "flagged: click to unflag" : "flag this episode", onclick: () => mark(e.index, { flagged: !e.flagged }) },
    e.flagged ? "★" : "☆")),
    h("td", { class: "num" }, e.index),
    h("td", {}, goalLabel(run, e.commanded_goal)),
    h("td", { class: "muted" }, goalLabel(run, e.start_state)),
    h("td", {}, goalLabel(run, e.end_state)),
    h("td", {}, h("span", { class: e.reached ? "yes" : "no" }, e.reached ? "✓ reached" : "✗ missed")),
    h("td", { class: "num" }, number(e.ret)),
    h("td", { class: "num" }, e.steps),
    h("td", { class: "num" }, number(e.entropy)),
    h("td", {}, h("input", { class: "note-input", testid: "episode-note", value: e.note ?? "", placeholder: "note…",
      "aria-label": `note on episode ${e.index}`, maxlength: 2000,
      onchange: (event) => mark(e.index, { note: event.currentTarget.value.trim() || null }) })),
    h("td", {}, replay && h("a", { class: "btn btn-small btn-ghost", testid: "episode-replay", target: "_blank", rel: "noopener",
      href: replay(e.index), title: "play this episode in the 3D view" }, "Replay ↗")));
}

export function mountRun(root, { id }) {
  const view = { run: null, path: [], episodesPage: 0, resetsOffset: 0, graph: null, density: null, closed: false, editing: false, flaggedOnly: false, viser: false, robot: null };
  const parts = Object.fromEntries(["head", "banner", "progress", "stats", "entropy", "success", "graph", "resets", "faults", "episodes"]
    .map((name) => [name, h("div", { class: `part part-${name}` })]));
  const queryHost = h("div", {});
  root.replaceChildren(h("div", { class: "loading" }, "Loading run…"));

  /** A robot run's link (patched by robot_link events, never rebuilt) and its faults. */
  function robotCard(run) {
    view.robot = robotPanel(run);
    return card("Robot", "robot-card", h("p", { class: "card-sub" }, "The robot this run practises on, behind its robot server: the link as the run's worker sees it, and the robot's own reading."),
      view.robot.node, h("h3", { class: "card-subtitle" }, "Faults"),
      h("p", { class: "card-sub" }, "Each time the robot stopped answering or restarted: the episode it cost, how long the run waited."), parts.faults);
  }

  function layout(run) {
    root.replaceChildren(
      parts.head, parts.banner, parts.progress, parts.stats, ...(run.config.robot ? [robotCard(run)] : []),
      h("div", { class: "grid-2" },
        card("Practice entropy", "entropy-card", h("p", { class: "card-sub" }, "Entropy of the goal-state visit density ρ after each episode; the dashed line is a uniform density."), parts.entropy),
        card("Long-horizon success", "success-card", h("p", { class: "card-sub" }, "Success rate over all inverted-goal tasks at each evaluation."), parts.success)),
      h("div", { class: "grid-graph" },
        card("Task graph", "graph-card", h("p", { class: "card-sub" }, "Goal states and the transitions seen between them; width grows with the count (demos · practice)."), parts.graph,
          h("div", { class: "legend" },
            h("span", { class: "lg lg-demo" }, "demos only"), h("span", { class: "lg lg-practice" }, "practised"),
            h("span", { class: "lg lg-planned" }, "planned / executed"), h("span", { class: "lg lg-off" }, "not planned on"), h("span", { class: "lg lg-current" }, "now"), h("span", { class: "lg lg-commanded" }, "commanded goal"))),
        card("Long-horizon query", "query-card", queryHost)),
      card("Human resets", "resets-card", h("p", { class: "card-sub" }, "Every reset the run asked for: why, who did it and when, and how long the robot waited."), parts.resets),
      card("Episodes", "episodes-card", parts.episodes));
  }

  function drawHead(run) {
    const stopping = run.phase === "stopping";  // the worker ends within seconds
    const phase = phaseText(run);
    swap(parts.head, [run.status, run.error, stopping, run.name, run.notes, phase, view.editing], () => h("div", { class: "page-head" },
      h("div", {},
        h("a", { class: "crumb", href: "#/runs" }, "← Runs"),
        h("h1", {}, `Run #${run.id} `, run.name && h("span", { class: "run-title", testid: "run-title" }, run.name, " "),
          statusPill(stopping ? "stopping" : run.status)),
        phase && h("p", { class: "phase", testid: "run-phase" }, phase),
        h("p", { class: "subtitle" }, run.started_at ? ["Started ", when(run.started_at)] : ["Created ", when(run.created_at)],
          run.finished_at ? [" · ended ", when(run.finished_at)] : null),
        configChips(run.config),
        view.editing ? annotationForm(run) : run.notes && h("p", { class: "run-notes", testid: "run-notes" }, run.notes)),
      h("div", { class: "head-actions", testid: "run-actions" },
        actionError, viserLink, exportTools,
        h("button", { class: "btn btn-ghost", type: "button", testid: "action-edit", hidden: view.editing,
          onclick: () => { view.editing = true; drawHead(view.run); } }, "Name & notes"),
        (stopping ? [] : ACTIONS[run.status] ?? []).map((action) => h("button", {
          class: `btn ${action === "stop" || action === "delete" ? "btn-danger" : ""}`, type: "button", testid: `action-${action}`,
          onclick: (e) => act(action, e.currentTarget) }, ACTION_TEXT[action])))));
    swap(parts.banner, [run.status, run.error, run.config.preset], () => h("div", { class: "notes-stack" },
      run.config.preset === "smoke" && h("div", { class: "info-box", testid: "smoke-note" },
        h("strong", {}, "A smoke run checks the wiring: "), SMOKE_NOTE),
      run.error
        ? h("div", { class: "error-box", testid: "run-error" }, h("strong", {}, run.status === "failed" ? "The run failed: " : "Note: "), run.error)
        : run.status === "interrupted"
          && h("div", { class: "info-box" }, "The server stopped while this run was active. Resume continues it from its last checkpoint.")));
  }

  function annotationForm(run) {
    const name = h("input", { type: "text", maxlength: 100, value: run.name ?? "", testid: "input-run-name", "aria-label": "run name", placeholder: "a name for this run" });
    const notes = h("textarea", { maxlength: 4000, rows: 3, testid: "input-run-notes", "aria-label": "notes", placeholder: "notes: what you tried, what you saw" }, run.notes ?? "");
    const error = h("p", { class: "error-text", testid: "annotation-error" });
    const save = async (event) => {
      event.preventDefault();
      try {
        view.run = await api(`/runs/${id}`, { method: "PATCH", body: { name: name.value, notes: notes.value } });
        view.editing = false;
        load();
      } catch (e) {
        error.textContent = e.message;
      }
    };
    return h("form", { class: "annotation", testid: "annotation-form", onsubmit: save },
      name, notes, error,
      h("div", { class: "form-actions" },
        h("button", { class: "btn", type: "button", onclick: () => { view.editing = false; drawHead(view.run); } }, "Cancel"),
        h("button", { class: "btn btn-primary", type: "submit", testid: "save-annotation" }, "Save")));
  }

  const actionError = h("span", { class: "error-text", testid: "action-error", role: "status" });
  const viserLink = h("a", { class: "btn btn-ghost", target: "_blank", rel: "noopener", testid: "viser-link", hidden: true }, "3D view ↗");
  viserUrl().then((url) => {
    if (url) {
      viserLink.href = `/api/runs/${id}/view`;  // selects this run in viser's picker, then redirects to it
      viserLink.hidden = false;
      view.viser = true;
      if (view.run) load();
    }
  });
  // The run's zip (app/api/run_export.py); the box adds its latest checkpoint.
  const withCheckpoint = h("input", { type: "checkbox", testid: "export-checkpoint", onchange: () => exportHref() });
  const exportLink = h("a", { class: "btn btn-ghost", testid: "export-link", download: "" }, "Download ↓");
  const exportHref = () => (exportLink.href = readUrl(`/runs/${id}/export`, withCheckpoint.checked ? { checkpoint: "true" } : {}));
  exportHref();
  const exportTools = h("span", { class: "export" }, exportLink,
    h("label", { class: "muted", title: "include the latest checkpoint (policy, replay buffer): can be large" }, withCheckpoint, " with checkpoint"));

  async function act(action, button) {
    if (ACTION_CONFIRM[action] && !confirm(ACTION_CONFIRM[action](id))) return;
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
    if (!run.goal_labels) {
      swap(parts.graph, "unbuilt", () => h("div", { class: "empty small", testid: "graph-empty" },
        "The task graph appears once the run has its demonstrations."));
      return;
    }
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
    drawStats();
  }

  /** The counters, from the run as last fetched (with the banner's reset, which is fetched on the
   *  same events), and the entropy as last fetched. */
  function drawStats() {
    const run = view.run;
    if (!run || !view.density) return;
    const { max_entropy: maxEntropy, entropy } = view.density;
    swap(parts.stats, [run.episodes, run.human_resets, run.current_state, run.commanded_goal, run.success_rate, run.path_length, entropy.at(-1), run.goal_labels],
      () => stats(run, maxEntropy, entropy.at(-1) ?? null));
  }

  async function mark(index, change) {
    actionError.textContent = "";
    try {
      await api(`/runs/${id}/episodes/${index}`, { method: "PATCH", body: change });
    } catch (error) {
      actionError.textContent = error.message;
    }
    load();
  }

  const flaggedFilter = h("input", { type: "checkbox", testid: "flagged-filter",
    onchange: () => { view.flaggedOnly = flaggedFilter.checked; view.episodesPage = 0; load(); } });
  const replay = (index) => `/api/runs/${id}/episodes/${index}/replay`; // loads it into viser, then redirects there

  function drawEpisodes(page, offset) {
    const run = view.run;
    if (document.activeElement?.matches(".note-input") && parts.episodes.contains(document.activeElement)) return; // a note is being typed: redraw once it is saved
    swap(parts.episodes, [page, offset, run.goal_labels, ACTIVE.has(run.status), view.flaggedOnly, view.viser], () => {
      const tools = h("div", { class: "table-tools" }, h("label", {}, flaggedFilter, " Flagged only"),
        view.flaggedOnly && h("span", { class: "muted", testid: "flagged-count" }, plural(page.total, "flagged episode")));
      if (!page.items.length) return h("div", {}, tools, h("div", { class: "empty small", testid: "episodes-empty" },
        view.flaggedOnly ? "No episode is flagged: ☆ in a row flags it."
          : ACTIVE.has(run.status) ? "No episode yet — the run is preparing (demonstrations, then pretraining)." : "This run has no practice episode."));
      const first = page.total - offset - page.items.length + 1; // rank of the newest shown, 1 = latest
      const go = (p) => () => { view.episodesPage = p; load(); };
      return h("div", {}, tools,
        h("div", { class: "table-scroll" }, h("table", { testid: "episodes-table" },
          h("thead", {}, h("tr", {}, ["", "#", "Commanded goal", "Start", "End", "Outcome", "Return", "Steps", "Entropy", "Note", ""].map((t) => h("th", {}, t)))),
          h("tbody", {}, [...page.items].reverse().map((e) => episodeRow(run, e, mark, view.viser ? replay : null))))),
        h("div", { class: "pager" },
          h("span", { class: "muted" }, `${first}–${first + page.items.length - 1} of ${plural(page.total, view.flaggedOnly ? "flagged episode" : "episode")}, newest first`),
          h("button", { class: "btn btn-small", type: "button", disabled: view.episodesPage === 0, onclick: go(view.episodesPage - 1) }, "← Newer"),
          h("button", { class: "btn btn-small", type: "button", disabled: offset === 0, onclick: go(view.episodesPage + 1) }, "Older →")));
    });
  }

  function drawResets(page) {
    swap(parts.resets, [page, view.resetsOffset], () => {
      if (!page.items.length) return h("div", { class: "empty small", testid: "resets-empty" }, "No reset asked for yet.");
      const go = (offset) => () => { view.resetsOffset = offset; load(); };
      const last = view.resetsOffset + page.items.length;
      return h("div", {},
        h("div", { class: "table-scroll" }, h("table", { testid: "resets-table" },
          h("thead", {}, h("tr", {}, ["#", "After episode", "Why", "Asked", "Done by", "Done", "Waited"].map((t) => h("th", {}, t)))),
          h("tbody", {}, page.items.map(resetRow)))),
        page.total > RESETS_PAGE && h("div", { class: "pager" },
          h("span", { class: "muted" }, `${view.resetsOffset + 1}–${last} of ${plural(page.total, "reset")}, newest first`),
          h("button", { class: "btn btn-small", type: "button", disabled: view.resetsOffset === 0, onclick: go(Math.max(0, view.resetsOffset - RESETS_PAGE)) }, "← Newer"),
          h("button", { class: "btn btn-small", type: "button", disabled: last >= page.total, onclick: go(view.resetsOffset + RESETS_PAGE) }, "Older →")));
    });
  }

  async function load() {
    if (view.closed) return;
    let run;
    let graph;
    try {
      [run, graph] = await Promise.all([api(`/runs/${id}`), api(`/runs/${id}/graph`)]);
    } catch (error) {
      if (view.closed) return;  // the operator left (a deleted run's page goes back to the list)
      root.replaceChildren(h("div", { class: "empty", testid: "run-missing" }, h("h2", {}, error.status === 404 ? `There is no run #${id}` : "Cannot load this run"),
        h("p", {}, error.message), h("a", { class: "btn", href: "#/runs" }, "Back to runs")));
      view.run = null;
      return;
    }
    if (view.closed) return;
    const labels = graph.nodes.map((node) => node.label);
    run.goal_labels = labels.every(Boolean) ? labels : null;
    const first = view.run === null;
    view.run = run;
    view.graph = graph;
    if (first) layout(run);
    view.robot?.show(run.robot);
    drawHead(run);
    // The query panel once there is a task graph to plan on; "Execute" only where a policy can run it.
    swap(queryHost, [run.goal_labels, run.config.elements, Boolean(run.goal_labels) && hasPolicy(run)], () => run.goal_labels
      ? queryPanel(() => view.run, (path) => { view.path = path; drawGraph(); }, hasPolicy(run))
      : h("div", { class: "empty small", testid: "query-unavailable" }, "Planning needs the task graph: it is built from the demonstrations."));
    swap(parts.progress, [run.status, run.phase, run.episodes, run.phase_progress, run.eta_s === null], () => progress(run));
    drawStats();
    drawGraph();
    const flagged = view.flaggedOnly ? { flagged: "true" } : {};
    const total = view.flaggedOnly ? (await api(`/runs/${id}/episodes${query({ ...flagged, limit: 1 })}`).catch(() => null))?.total ?? 0 : run.episodes;
    const slice = newestFirst(total, view.episodesPage);
    const [episodes, density, evaluations, resets, faults] = await Promise.all([
      api(`/runs/${id}/episodes${query({ ...slice, ...flagged })}`),
      api(`/runs/${id}/density`), api(`/runs/${id}/evaluations?limit=1000`),
      api(`/runs/${id}/resets${query({ offset: view.resetsOffset, limit: RESETS_PAGE })}`),
      run.config.robot ? api(`/runs/${id}/faults?limit=20`) : null]).catch(() => []);
    if (!episodes || view.closed) return;
    view.density = density;
    drawPlots(evaluations.items);
    drawGraph();
    drawResets(resets);
    if (faults) swap(parts.faults, faults, () => faultsTable(faults));
    drawEpisodes(episodes, slice.offset);
  }

  load();
  const soon = throttle(load, 600);
  // run_status events carry the run itself (its id is `id`); the others name it as `run_id`.
  const concerns = (event) => event.type === "poll" || (event.type === "run_status" ? event.id : event.run_id) === id;
  const onEvent = (event) => {
    if (!concerns(event)) return;
    if (event.type === "robot_link") view.robot?.show(event.robot); // once a second: the panel alone, in place
    else soon();
  };
  return { onEvent, close: () => { view.closed = true; } };
}
