// One run's page: live status, controls, the entropy and success curves, the task graph, the
// long-horizon query, a robot run's link and faults, and the episodes table (flag, note, replay in
// viser). A Preact tree (ui.js): every event that touches the run refetches what it shows and the
// tree is patched, so the head's buttons, the episodes' note fields, the name & notes form, the
// plots' zoom and hover stay the nodes they were; the robot's link, which comes once a second, is
// patched in place.
import { api, query, readUrl } from "../api.js";
import { taskGraph } from "../graph.js";
import { ACTIVE, goalLabel, nodesWith, number, percent, phaseText, plural } from "../format.js";
import { throttle } from "../live.js";
import { LineChart } from "../plots.js";
import { h as domH } from "../dom.js";
import { faultsTable, robotPanel } from "../robot.js";
import { Built, h, html, render } from "../ui.js";
import { queryPanel } from "./query.js";
import { presetFacts, queueNote, serverInfo } from "./queue.js";

const { statusPill, when, counting, elapsedText, eta } = nodesWith(h);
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
const PHASE_BAR = {
  demos: "Generating demonstrations", pretraining: "Pretraining on demonstrations", evaluating: "Evaluating the long-horizon tasks",
};

function Card({ title, testid, sub, children }) {
  return html`<section class="card" testid=${testid}><h2 class="card-title">${title}</h2>
    ${sub && html`<p class="card-sub">${sub}</p>`}${children}</section>`;
}

function Stat({ label, value, testid, sub }) {
  return html`<div class="stat"><div class="stat-label">${label}</div>
    <div class="stat-value" testid=${testid}>${value}</div>${sub && html`<div class="stat-sub">${sub}</div>`}</div>`;
}

/** When the run asks for a human reset (RunConfig.reset_policy). */
function resetSchedule(cfg) {
  return cfg.reset_policy === "on_demand" ? "resets on demand" : `reset every ${cfg.reset_every}`;
}

function ConfigChips({ cfg }) {
  const chips = [cfg.elements.join(" · "), resetSchedule(cfg), `${cfg.episodes} episodes`, `seed ${cfg.seed}`,
    cfg.preset, cfg.selector.replaceAll("_", " "), cfg.graph_weights === "learned" && "learned graph",
    cfg.auto_reset ? "auto reset" : "human resets",
    cfg.robot && `robot: ${cfg.robot}`, cfg.robot && cfg.auto_setup && "auto setup",
    cfg.dataset && `demos: ${cfg.dataset}`].filter(Boolean);
  return html`<ul class="chips" testid="run-config">${chips.map((t) => html`<li key=${t}>${t}</li>`)}</ul>`;
}

/** The current phase's bar (demos, pretraining, evaluation; while paused or waiting, the phase it
 *  was in), else the practice episodes'; with the run's elapsed time (standing still while paused,
 *  "took …" once ended) and the phase's estimate, both ticking. */
function Progress({ run }) {
  const p = run.phase_progress;
  const phase = p?.phase ?? run.phase;
  const building = Boolean(PHASE_BAR[phase] && p);
  const [done, total, bar] = building ? [p.done, p.total, PHASE_BAR[phase]] : [run.episodes, run.config.episodes, "Practice episodes"];
  const text = run.status === "paused" ? `Paused · ${bar}` : bar;
  const share = total ? Math.min(1, done / total) : 0;
  const time = elapsedText(run);
  const left = eta(run);
  return html`<div class="progress-wrap" testid="run-progress">
    <div class="progress-text"><span testid="progress-label">${text}</span>
      <span class="muted">${done} / ${total}${time && [" · ", time]}${left && [" · ", left]}</span></div>
    <div class="progress"><div class=${`progress-bar ${building ? "building" : ""}`} style=${`width:${(share * 100).toFixed(1)}%`}></div></div>
  </div>`;
}

/** Why a reset was asked; a setup (a robot run's evaluation) says which scene, and why it was asked again. */
function resetWhy(r) {
  if (r.kind !== "setup") return r.reason ?? "—";
  return `setup: ${r.target_label ?? `state ${r.target_state}`}${r.reason ? ` (${r.reason})` : ""}`;
}

function ResetRow({ r }) {
  // a pending reset's wait counts on until the operator acknowledges it
  const waited = r.waited_s === null || r.waited_s === undefined ? "—" : counting(r.waited_s, r.status === "pending");
  return html`<tr testid="reset-row" data-kind=${r.kind}>
    <td class="num">${r.number}</td><td class="num">${r.episode}</td><td class="muted">${resetWhy(r)}</td>
    <td>${when(r.requested_at)}</td>
    <td testid="reset-by">${r.status === "acknowledged" ? r.acknowledged_by : html`<span class=${`pill pill-${r.status}`}>${r.status}</span>`}</td>
    <td>${when(r.acknowledged_at)}</td><td class="num" testid="reset-waited">${waited}</td></tr>`;
}

/** Who may query the policy: a run that has one (practising, or paused or ended after it practised). */
function hasPolicy(run) {
  return ["practising", "evaluating", "waiting_for_reset"].includes(run.phase) || run.episodes > 0;
}

/** "no evaluation yet", said as the run's preset evaluates: every n episodes, or only at the end. */
function noEvaluationYet(run, facts) {
  const every = facts?.eval_every;
  if (every === undefined) return "no evaluation yet";
  return every ? `no evaluation yet (every ${every} episodes)` : "no evaluation yet (this preset evaluates once, at the end)";
}

function successEmpty(run, facts) {
  const every = facts?.eval_every;
  if (every === undefined) return "No evaluation yet.";
  if (!every) return `No evaluation yet: the ${run.config.preset} preset evaluates once, after the last episode.`;
  return `No evaluation yet: the ${run.config.preset} preset evaluates after pretraining and every ${every} episodes.`;
}

function Stats({ run, density, facts }) {
  const maxEntropy = density.max_entropy;
  const last = density.entropy.at(-1) ?? null;
  const cfg = run.config;
  return html`<div class="stats">
    <${Stat} label="Episodes" value=${run.episodes} testid="stat-episodes" sub=${`of ${cfg.episodes}`} />
    <${Stat} label="Human resets" value=${run.human_resets} testid="stat-resets"
      sub=${cfg.auto_reset ? "acknowledged automatically" : cfg.reset_policy === "on_demand" ? "when practice is stuck" : `every ${cfg.reset_every} episodes`} />
    <${Stat} label="Current state" value=${goalLabel(run, run.current_state)} testid="stat-state"
      sub=${run.commanded_goal !== null && run.commanded_goal !== undefined ? `commanded: ${goalLabel(run, run.commanded_goal)}` : null} />
    <${Stat} label="Practice entropy" value=${last === null ? "—" : `${number(last)} bits`} testid="stat-entropy" sub=${`max ${number(maxEntropy)} bits`} />
    <${Stat} label="Long-horizon success" value=${percent(run.success_rate)} testid="stat-success"
      sub=${run.path_length !== null && run.path_length !== undefined ? `mean path ${number(run.path_length, 1)}` : noEvaluationYet(run, facts)} />
  </div>`;
}

/** The API lists episodes oldest first; page p of the newest-first table is this slice of it. */
function newestFirst(total, p) {
  const end = Math.max(0, total - p * EPISODES_PAGE);
  const offset = Math.max(0, end - EPISODES_PAGE);
  return { offset, limit: Math.max(1, end - offset) };
}

/** One episode. `mark` PATCHes its flag or note; `replay` is the viser link (null: no 3D view). The note
 *  field is the browser's own (defaultValue): a live update never overwrites what is being typed. */
function EpisodeRow({ run, e, mark, replay }) {
  return html`<tr testid="episode-row" data-episode=${e.index}>
    <td><button class="flag" type="button" testid="episode-flag" aria-pressed=${String(e.flagged)}
      title=${e.flagged ? "flagged: click to unflag" : "flag this episode"} onClick=${() => mark(e.index, { flagged: !e.flagged })}>${e.flagged ? "★" : "☆"}</button></td>
    <td class="num">${e.index}</td><td>${goalLabel(run, e.commanded_goal)}</td>
    <td class="muted">${goalLabel(run, e.start_state)}</td><td>${goalLabel(run, e.end_state)}</td>
    <td><span class=${e.reached ? "yes" : "no"}>${e.reached ? "✓ reached" : "✗ missed"}</span></td>
    <td class="num">${number(e.ret)}</td><td class="num">${e.steps}</td><td class="num">${number(e.entropy)}</td>
    <td><input class="note-input" testid="episode-note" defaultValue=${e.note ?? ""} placeholder="note…"
      aria-label=${`note on episode ${e.index}`} maxlength="2000"
      onChange=${(event) => mark(e.index, { note: event.currentTarget.value.trim() || null })} /></td>
    <td>${replay && html`<a class="btn btn-small btn-ghost" testid="episode-replay" target="_blank" rel="noopener"
      href=${replay(e.index)} title="play this episode in the 3D view">Replay ↗</a>`}</td></tr>`;
}

function Pager({ text, newer, older, testid }) {
  return html`<div class="pager" testid=${testid}><span class="muted">${text}</span>
    <button class="btn btn-small" type="button" disabled=${!newer} onClick=${newer}>← Newer</button>
    <button class="btn btn-small" type="button" disabled=${!older} onClick=${older}>Older →</button></div>`;
}

function Episodes({ view, ctl }) {
  const { run, episodes: page, slice } = view;
  const tools = html`<div class="table-tools"><label><input type="checkbox" testid="flagged-filter" checked=${view.flaggedOnly}
      onChange=${(e) => ctl.flaggedOnly(e.currentTarget.checked)} /> Flagged only</label>
    ${view.flaggedOnly && html`<span class="muted" testid="flagged-count">${plural(page.total, "flagged episode")}</span>`}</div>`;
  if (!page.items.length) {
    return html`<div>${tools}<div class="empty small" testid="episodes-empty">${view.flaggedOnly ? "No episode is flagged: ☆ in a row flags it."
      : ACTIVE.has(run.status) ? "No episode yet — the run is preparing (demonstrations, then pretraining)." : "This run has no practice episode."}</div></div>`;
  }
  const first = page.total - slice.offset - page.items.length + 1; // rank of the newest shown, 1 = latest
  const replay = view.viser ? (index) => `/api/runs/${run.id}/episodes/${index}/replay` : null; // loads it into viser, then redirects there
  return html`<div>${tools}
    <div class="table-scroll"><table testid="episodes-table">
      <thead><tr>${["", "#", "Commanded goal", "Start", "End", "Outcome", "Return", "Steps", "Entropy", "Note", ""].map((t, i) => html`<th key=${i}>${t}</th>`)}</tr></thead>
      <tbody>${[...page.items].reverse().map((e) => html`<${EpisodeRow} key=${e.index} run=${run} e=${e} mark=${ctl.mark} replay=${replay} />`)}</tbody>
    </table></div>
    <${Pager} text=${`${first}–${first + page.items.length - 1} of ${plural(page.total, view.flaggedOnly ? "flagged episode" : "episode")}, newest first`}
      newer=${view.episodesPage > 0 && (() => ctl.episodesPage(view.episodesPage - 1))}
      older=${slice.offset > 0 && (() => ctl.episodesPage(view.episodesPage + 1))} />
  </div>`;
}

function Resets({ view, ctl }) {
  const page = view.resets;
  if (!page.items.length) return html`<div class="empty small" testid="resets-empty">No reset asked for yet.</div>`;
  const last = view.resetsOffset + page.items.length;
  return html`<div>
    <div class="table-scroll"><table testid="resets-table">
      <thead><tr>${["#", "After episode", "Why", "Asked", "Done by", "Done", "Waited"].map((t) => html`<th key=${t}>${t}</th>`)}</tr></thead>
      <tbody>${page.items.map((r) => html`<${ResetRow} key=${r.id} r=${r} />`)}</tbody></table></div>
    ${page.total > RESETS_PAGE && html`<${Pager} text=${`${view.resetsOffset + 1}–${last} of ${plural(page.total, "reset")}, newest first`}
      newer=${view.resetsOffset > 0 && (() => ctl.resetsOffset(Math.max(0, view.resetsOffset - RESETS_PAGE)))}
      older=${last < page.total && (() => ctl.resetsOffset(view.resetsOffset + RESETS_PAGE))} />`}
  </div>`;
}

/** Name & notes: the browser keeps what is typed (defaultValue); Save sends both. */
function AnnotationForm({ run, view, ctl }) {
  const save = (event) => {
    event.preventDefault();
    const form = event.currentTarget;
    ctl.annotate(form.elements.name.value, form.elements.notes.value);
  };
  return html`<form class="annotation" testid="annotation-form" onSubmit=${save}>
    <input type="text" name="name" maxlength="100" defaultValue=${run.name ?? ""} testid="input-run-name" aria-label="run name" placeholder="a name for this run" />
    <textarea name="notes" maxlength="4000" rows="3" testid="input-run-notes" aria-label="notes" placeholder="notes: what you tried, what you saw" defaultValue=${run.notes ?? ""}></textarea>
    <p class="error-text" testid="annotation-error">${view.annotationError}</p>
    <div class="form-actions"><button class="btn" type="button" onClick=${() => ctl.editing(false)}>Cancel</button>
      <button class="btn btn-primary" type="submit" testid="save-annotation">Save</button></div></form>`;
}

function Head({ view, ctl }) {
  const run = view.run;
  const stopping = run.phase === "stopping"; // the worker ends within seconds
  const phase = phaseText(run);
  const exportHref = readUrl(`/runs/${run.id}/export`, view.withCheckpoint ? { checkpoint: "true" } : {});
  return html`<div class="page-head">
    <div class="page-head-main">
      <a class="crumb" href="#/runs">← Runs</a>
      <h1>Run #${run.id} ${run.name && html`<span class="run-title" testid="run-title">${run.name} </span>`}${statusPill(stopping ? "stopping" : run.status)}</h1>
      ${phase && html`<p class="phase" testid="run-phase">${phase}</p>`}
      <p class="subtitle">${run.started_at ? ["Started ", when(run.started_at)] : ["Created ", when(run.created_at)]}${run.finished_at && [" · ended ", when(run.finished_at)]}</p>
      <${ConfigChips} cfg=${run.config} />
      ${view.editing ? html`<${AnnotationForm} run=${run} view=${view} ctl=${ctl} />` : run.notes && html`<p class="run-notes" testid="run-notes">${run.notes}</p>`}
    </div>
    <div class="head-actions" testid="run-actions">
      <span class="error-text" testid="action-error" role="status">${view.actionError}</span>
      <a class="btn btn-ghost" target="_blank" rel="noopener" testid="viser-link" hidden=${!view.viser} href=${view.viser ? `/api/runs/${run.id}/view` : undefined}>3D view ↗</a>
      <span class="export"><a class="btn btn-ghost" testid="export-link" download="" href=${exportHref}>Download ↓</a>
        <label class="muted" title="include the latest checkpoint (policy, replay buffer): can be large">
          <input type="checkbox" testid="export-checkpoint" checked=${view.withCheckpoint} onChange=${(e) => ctl.withCheckpoint(e.currentTarget.checked)} /> with checkpoint</label></span>
      <button class="btn btn-ghost" type="button" testid="action-edit" hidden=${view.editing} onClick=${() => ctl.editing(true)}>Name & notes</button>
      ${(stopping ? [] : ACTIONS[run.status] ?? []).map((action) => html`<button key=${action}
        class=${`btn ${action === "stop" || action === "delete" ? "btn-danger" : ""}`} type="button" testid=${`action-${action}`}
        disabled=${view.busy === action} onClick=${() => ctl.act(action)}>${ACTION_TEXT[action]}</button>`)}
    </div></div>`;
}

function Notes({ run, queue }) {
  return html`<div class="notes-stack">
    ${run.status === "queued" && queue && html`<div class="info-box" testid="queue-note">${queue}</div>`}
    ${run.config.preset === "smoke" && html`<div class="info-box" testid="smoke-note"><strong>A smoke run checks the wiring: </strong>${SMOKE_NOTE}</div>`}
    ${run.error
      ? html`<div class="error-box" testid="run-error"><strong>${run.status === "failed" ? "The run failed: " : "Note: "}</strong>${run.error}</div>`
      : run.status === "interrupted" && html`<div class="info-box">The server stopped while this run was active. Resume continues it from its last checkpoint.</div>`}
  </div>`;
}

/** A hand-built placeholder for a Built slot (dom.js builds real nodes). */
function emptyNode(testid, text) {
  return domH("div", { class: "empty small", testid }, text);
}

const LEGEND = [["lg-demo", "demos only"], ["lg-practice", "practised"], ["lg-planned", "planned / executed"], ["lg-off", "not planned on"], ["lg-current", "now"], ["lg-commanded", "commanded goal"]];

function RunPage({ view, ctl }) {
  if (view.missing) {
    return html`<div class="empty" testid="run-missing"><h2>${view.missing.status === 404 ? `There is no run #${view.id}` : "Cannot load this run"}</h2>
      <p>${view.missing.message}</p><a class="btn" href="#/runs">Back to runs</a></div>`;
  }
  const run = view.run;
  if (!run) return html`<div class="loading">Loading run…</div>`;
  const facts = presetFacts(run.config.preset);
  const density = view.density;
  const plannable = Boolean(run.goal_labels);
  return html`<div class="run-page">
    <div class="part part-head"><${Head} view=${view} ctl=${ctl} /></div>
    <div class="part part-banner"><${Notes} run=${run} queue=${view.queue} /></div>
    <div class="part part-progress"><${Progress} run=${run} /></div>
    <div class="part part-stats">${density && html`<${Stats} run=${run} density=${density} facts=${facts} />`}</div>
    ${run.config.robot && html`<${Card} title="Robot" testid="robot-card" sub="The robot this run practises on, behind its robot server: the link as the run's worker sees it, and the robot's own reading.">
      <${Built} deps=${run.id} build=${(el) => { view.robotPanel = robotPanel(run); el.replaceChildren(view.robotPanel.node); view.robotPanel.show(view.robotLink ?? run.robot); return null; }} />
      <h3 class="card-subtitle">Faults</h3>
      <p class="card-sub">Each time the robot stopped answering or restarted: the episode it cost, how long the run waited.</p>
      ${view.faults && html`<${Built} class="part part-faults" deps=${view.faults} build=${() => faultsTable(view.faults)} />`}
    <//>`}
    <div class="grid-2">
      <${Card} title="Practice entropy" testid="entropy-card" sub="Entropy of the goal-state visit density ρ after each episode; the dashed line is a uniform density.">
        <div class="part part-entropy">${density && html`<${LineChart} points=${density.episodes.map((episode, i) => ({ x: episode, y: density.entropy[i] }))}
          yMax=${Math.max(density.max_entropy, 0.5) * 1.08} reference=${{ y: density.max_entropy, label: `max log₂ ${density.n_goals} = ${number(density.max_entropy)} bits` }}
          format=${(v) => v.toFixed(1)} xLabel="episode" testid="entropy-plot" empty="The curve starts with the first practice episode." />`}</div>
      <//>
      <${Card} title="Long-horizon success" testid="success-card" sub="Success rate over all inverted-goal tasks at each evaluation.">
        <div class="part part-success">${view.evaluations && html`<${LineChart} points=${view.evaluations.map((e) => ({ x: e.episode, y: e.success_rate }))}
          yMax=${1.05} markers=${true} format=${(v) => `${Math.round(v * 100)}%`} xLabel="episode" testid="success-plot" empty=${successEmpty(run, facts)} />`}</div>
      <//>
    </div>
    <div class="grid-graph">
      <${Card} title="Task graph" testid="graph-card" sub="Goal states and the transitions seen between them; width grows with the count (demos · practice).">
        <${Built} class="part part-graph" deps=${plannable ? [view.graph, view.density?.density ?? [], run.current_state, run.commanded_goal, view.path, run.goal_labels] : "unbuilt"}
          build=${() => (plannable ? taskGraph(run, view.graph.edges, view.density?.density ?? [], view.path)
            : emptyNode("graph-empty", "The task graph appears once the run has its demonstrations."))} />
        <div class="legend">${LEGEND.map(([cls, text]) => html`<span key=${cls} class=${`lg ${cls}`}>${text}</span>`)}</div>
      <//>
      <${Card} title="Long-horizon query" testid="query-card">
        <${Built} deps=${[run.goal_labels, run.config.elements, plannable && hasPolicy(run)]} build=${() => {
          if (plannable) return queryPanel(() => view.run, (path) => ctl.path(path), hasPolicy(run));
          return emptyNode("query-unavailable", "Planning needs the task graph: it is built from the demonstrations.");
        }} />
      <//>
    </div>
    <${Card} title="Human resets" testid="resets-card" sub="Every reset the run asked for: why, who did it and when, and how long the robot waited.">
      <div class="part part-resets">${view.resets && html`<${Resets} view=${view} ctl=${ctl} />`}</div>
    <//>
    <${Card} title="Episodes" testid="episodes-card"><div class="part part-episodes">${view.episodes && html`<${Episodes} view=${view} ctl=${ctl} />`}</div><//>
  </div>`;
}

export function mountRun(root, { id }) {
  const view = {
    id, run: null, graph: null, density: null, evaluations: null, episodes: null, resets: null, faults: null, slice: null,
    path: [], episodesPage: 0, resetsOffset: 0, closed: false, editing: false, flaggedOnly: false, viser: false,
    withCheckpoint: false, busy: null, actionError: "", annotationError: "", queue: null, missing: null, robotPanel: null, robotLink: null,
  };
  root.replaceChildren();
  const draw = () => { if (!view.closed) render(html`<${RunPage} view=${view} ctl=${ctl} />`, root); };

  const ctl = {
    async act(action) {
      if (ACTION_CONFIRM[action] && !confirm(ACTION_CONFIRM[action](id))) return;
      view.busy = action;
      view.actionError = "";
      draw();
      try {
        if (action === "delete") {
          await api(`/runs/${id}`, { method: "DELETE" });
          location.hash = "#/runs";
          return;
        }
        await api(`/runs/${id}/${action}`, { method: "POST" });
      } catch (error) {
        view.actionError = error.message;
      }
      view.busy = null;
      draw();
      load();
    },
    async mark(index, change) {
      view.actionError = "";
      try {
        await api(`/runs/${id}/episodes/${index}`, { method: "PATCH", body: change });
      } catch (error) {
        view.actionError = error.message;
      }
      load();
    },
    async annotate(name, notes) {
      try {
        view.run = { ...view.run, ...(await api(`/runs/${id}`, { method: "PATCH", body: { name, notes } })), goal_labels: view.run.goal_labels };
        view.editing = false;
        view.annotationError = "";
      } catch (error) {
        view.annotationError = error.message;
      }
      draw();
      load();
    },
    editing(on) { view.editing = on; view.annotationError = ""; draw(); },
    withCheckpoint(on) { view.withCheckpoint = on; draw(); },
    flaggedOnly(on) { view.flaggedOnly = on; view.episodesPage = 0; load(); },
    episodesPage(p) { view.episodesPage = p; load(); },
    resetsOffset(o) { view.resetsOffset = o; load(); },
    path(path) { view.path = path; draw(); },
  };

  serverInfo().then((info) => {
    if (info.viser) {
      view.viser = true;
      draw();
    }
  });

  async function load() {
    if (view.closed) return;
    let run;
    let graph;
    try {
      [run, graph] = await Promise.all([api(`/runs/${id}`), api(`/runs/${id}/graph`), serverInfo()]);
    } catch (error) {
      if (view.closed) return; // the operator left (a deleted run's page goes back to the list)
      view.missing = error;
      view.run = null;
      draw();
      return;
    }
    if (view.closed) return;
    view.missing = null;
    const labels = graph.nodes.map((node) => node.label);
    run.goal_labels = labels.every(Boolean) ? labels : null;
    view.run = run;
    view.robotLink = run.robot;
    view.graph = graph;
    view.queue = run.status === "queued" ? await queueNote(run).catch(() => null) : null;
    draw();
    view.robotPanel?.show(view.robotLink ?? run.robot);
    const flagged = view.flaggedOnly ? { flagged: "true" } : {};
    const total = view.flaggedOnly ? (await api(`/runs/${id}/episodes${query({ ...flagged, limit: 1 })}`).catch(() => null))?.total ?? 0 : run.episodes;
    const slice = newestFirst(total, view.episodesPage);
    const [episodes, density, evaluations, resets, faults] = await Promise.all([
      api(`/runs/${id}/episodes${query({ ...slice, ...flagged })}`),
      api(`/runs/${id}/density`), api(`/runs/${id}/evaluations?limit=1000`),
      api(`/runs/${id}/resets${query({ offset: view.resetsOffset, limit: RESETS_PAGE })}`),
      run.config.robot ? api(`/runs/${id}/faults?limit=20`) : null]).catch(() => []);
    if (!episodes || view.closed) return;
    // while a note is being typed its row stays on the page (a new episode would push the page's last row off)
    const typing = document.activeElement?.matches?.(".note-input") && root.contains(document.activeElement);
    if (!typing) Object.assign(view, { episodes, slice });
    Object.assign(view, { density, evaluations: evaluations.items, resets, faults });
    draw();
  }

  load();
  const soon = throttle(load, 600);
  // run_status events carry the run itself (its id is `id`); the others name it as `run_id`.
  const concerns = (event) => event.type === "poll" || (event.type === "run_status" ? event.id : event.run_id) === id;
  const onEvent = (event) => {
    if (!concerns(event)) return;
    if (event.type === "robot_link") { // once a second: the panel alone, in place
      view.robotLink = event.robot;
      view.robotPanel?.show(event.robot);
    } else soon();
  };
  return { onEvent, close: () => { view.closed = true; render(null, root); } };
}
