// The runs list: the history of practice runs, newest first, filterable by status; runs ticked in
// it are compared on one page (views/compare.js). A Preact tree with one keyed row per run, so a
// live update patches the rows that changed (a box being ticked, a link under the pointer stay). On
// a phone each row is a card of labelled lines (style.css), not a table to scroll sideways.
import { api, query } from "../api.js";
import { STATUSES, nodesWith, percent, phaseText } from "../format.js";
import { throttle } from "../live.js";
import { h, html, render } from "../ui.js";
import { MAX_COMPARED } from "./compare.js";

const { statusPill, when, elapsedText, eta } = nodesWith(h);
const PAGE = 20;
const RUN_EVENTS = new Set(["run_status", "episode_ended", "reset_due", "reset_acknowledged", "evaluation", "run_deleted", "poll"]);
const COLUMNS = ["Run", "Status", "Elements", "Preset · selector", "Episodes", "Human resets", "Success", "Started"];

function Row({ run, picked, onPick }) {
  const cfg = run.config;
  const open = () => (location.hash = `#/runs/${run.id}`);
  const stop = (e) => e.stopPropagation();
  const phase = phaseText(run);
  const left = eta(run);
  return html`<tr class="clickable" testid="run-row" data-run-id=${run.id} onClick=${open}>
    <td class="pick" onClick=${stop}><input type="checkbox" testid="compare-pick" aria-label=${`compare run #${run.id}`}
      checked=${picked} onChange=${(e) => onPick(run.id, e.currentTarget.checked)} /></td>
    <td class="num" data-label="Run"><a href=${`#/runs/${run.id}`} onClick=${stop}>#${run.id}</a>
      ${run.name && html`<div class="run-name" testid="run-name">${run.name}</div>`}</td>
    <td data-label="Status">${statusPill(run.phase === "stopping" ? "stopping" : run.status)}
      <div class="phase muted" testid="run-phase">${phase}${phase && left && " · "}${left}</div></td>
    <td data-label="Elements"><span class="elements">${cfg.elements.join(" · ")}</span>
      ${cfg.robot && html`<div class="run-robot muted" testid="run-robot" title="practises on this robot">on robot ${cfg.robot}</div>`}</td>
    <td class="muted" data-label="Preset">${cfg.preset} · ${cfg.selector.replaceAll("_", " ")}</td>
    <td class="num" data-label="Episodes"><span testid="run-episodes">${run.episodes}</span><span class="muted"> / ${cfg.episodes}</span></td>
    <td class="num" testid="run-resets" data-label="Human resets">${run.human_resets}</td>
    <td class="num" data-label="Success">${percent(run.success_rate)}</td>
    <td class="muted" data-label="Started">${when(run.started_at ?? run.created_at)}${run.started_at && html`<div>${elapsedText(run)}</div>`}</td>
  </tr>`;
}

function EmptyState({ status }) {
  return html`<div class="empty" testid="runs-empty"><div class="empty-art" aria-hidden="true">◇</div>
    ${status ? html`<p>No run is ${status.replaceAll("_", " ")}.</p>` : html`<h2>No practice runs yet</h2>
      <p>Start a run: dbap pretrains on demonstrations, then practices on its own and calls you for a reset every few episodes.</p>
      <a class="btn btn-primary" href="#/new">Start your first run</a>`}</div>`;
}

function RunsPage({ state, ctl }) {
  const { page, picked } = state;
  const count = picked.size;
  let body;
  if (state.error) body = html`<div class="error-box">${state.error}</div>`;
  else if (!page) body = html`<div class="loading">Loading runs…</div>`;
  else if (!page.items.length) body = html`<${EmptyState} status=${state.status} />`;
  else {
    const last = Math.min(page.total, state.offset + PAGE);
    body = html`<div>
      <div class="table-scroll runs-scroll"><table testid="runs-table" class="runs-table">
        <thead><tr><th class="pick" title="compare">⇆</th>${COLUMNS.map((t) => html`<th key=${t}>${t}</th>`)}</tr></thead>
        <tbody>${page.items.map((run) => html`<${Row} key=${run.id} run=${run} picked=${picked.has(run.id)} onPick=${ctl.pick} />`)}</tbody>
      </table></div>
      <div class="pager" testid="pager"><span class="muted">${state.offset + 1}–${last} of ${page.total}</span>
        <button class="btn btn-small" type="button" disabled=${state.offset === 0} onClick=${() => ctl.offset(Math.max(0, state.offset - PAGE))}>← Newer</button>
        <button class="btn btn-small" type="button" disabled=${last >= page.total} onClick=${() => ctl.offset(state.offset + PAGE)} testid="next-page">Older →</button></div>
    </div>`;
  }
  return html`<div class="page-head">
      <div><h1>Practice runs</h1><p class="subtitle">Every run this server has kept, newest first.</p></div>
      <div class="head-actions">
        <select testid="status-filter" aria-label="filter by status" value=${state.status} onChange=${(e) => ctl.status(e.currentTarget.value)}>
          <option value="">All statuses</option>${STATUSES.map((st) => html`<option key=${st} value=${st}>${st.replaceAll("_", " ")}</option>`)}</select>
        <button class="btn" type="button" testid="compare-runs" disabled=${count < 2 || count > MAX_COMPARED}
          title=${`tick 2 to ${MAX_COMPARED} runs to compare them`} onClick=${ctl.compare}>${count ? `Compare ${count}` : "Compare"}</button>
        <a class="btn btn-primary" href="#/new" testid="new-run-link">New run</a>
      </div></div>
    <div class="card table-card">${body}</div>`;
}

export function mountRuns(root) {
  const state = { status: "", offset: 0, page: null, error: null, picked: new Set(), closed: false }; // picked: kept across pages and refreshes
  root.replaceChildren();
  const draw = () => { if (!state.closed) render(html`<${RunsPage} state=${state} ctl=${ctl} />`, root); };
  const ctl = {
    pick(id, on) {
      if (on) state.picked.add(id); else state.picked.delete(id);
      draw();
    },
    compare() { location.hash = `#/compare?runs=${[...state.picked].sort((a, b) => a - b).join(",")}`; },
    status(status) { state.status = status; state.offset = 0; load(); },
    offset(offset) { state.offset = offset; load(); },
  };

  async function load() {
    try {
      const page = await api(`/runs${query({ status: state.status, limit: PAGE, offset: state.offset })}`);
      if (page.items.length === 0 && state.offset > 0) {
        state.offset = Math.max(0, state.offset - PAGE);
        return load();
      }
      Object.assign(state, { page, error: null });
    } catch (error) {
      state.error = error.message;
    }
    draw();
    return null;
  }

  draw();
  load();
  const soon = throttle(load, 1000);
  return { onEvent: (event) => RUN_EVENTS.has(event.type) && soon(), close: () => { state.closed = true; render(null, root); } };
}
