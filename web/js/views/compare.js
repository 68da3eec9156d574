// Compare runs: 2–6 runs' long-horizon success, path length and practice entropy, each metric on
// one plot with a curve per run (#/compare?runs=1,2,3). The runs list picks them. A Preact tree:
// live updates append to the plots (uPlot's setData), keeping each plot's zoom, hover and smoothing.
import { api } from "../api.js";
import { number } from "../format.js";
import { throttle } from "../live.js";
import { OverlayChart } from "../plots.js";
import { html, render } from "../ui.js";
import { presetFacts, serverInfo } from "./queue.js";

export const MAX_COMPARED = 6;

/** The run ids of a #/compare?runs=… address (unique, in the order given). */
export function comparedIds(hash) {
  const list = new URLSearchParams(hash.split("?")[1] ?? "").get("runs") ?? "";
  return [...new Set(list.split(",").filter((id) => /^\d+$/.test(id)).map(Number))];
}

async function series(id) {
  const [run, density, evaluations] = await Promise.all([
    api(`/runs/${id}`), api(`/runs/${id}/density`), api(`/runs/${id}/evaluations?limit=1000`)]);
  const cfg = run.config;
  return {
    id, preset: cfg.preset, label: `#${id} · ${run.name ?? `${cfg.elements.join("+")} · ${cfg.preset}`} · seed ${cfg.seed}`, maxEntropy: density.max_entropy,
    success: evaluations.items.map((e) => ({ x: e.episode, y: e.success_rate })),
    pathLength: evaluations.items.map((e) => ({ x: e.episode, y: e.path_length })),
    entropy: density.episodes.map((episode, i) => ({ x: episode, y: density.entropy[i] })),
  };
}

/** "a failed task counts its budget, 3" — each run's own (its preset's max_high_level_steps); where
 *  the runs differ, each one's. */
function budgetText(runs) {
  const budgets = runs.map((run) => presetFacts(run.preset)?.max_high_level_steps);
  if (budgets.some((b) => b === undefined)) return "a failed task counts its sub-goal budget";
  if (new Set(budgets).size === 1) return `a failed task counts the budget, ${budgets[0]}`;
  return `a failed task counts its run's budget: ${runs.map((run, i) => `#${run.id} ${budgets[i]}`).join(", ")}`;
}

function PlotCard({ title, sub, children }) {
  return html`<section class="card"><h2 class="card-title">${title}</h2><p class="card-sub">${sub}</p>${children}</section>`;
}

function ComparePage({ ids, state }) {
  let body;
  if (ids.length < 2 || ids.length > MAX_COMPARED) {
    body = html`<div class="error-box" testid="compare-error">Pick 2 to ${MAX_COMPARED} runs to compare (this address names ${ids.length}).</div>`;
  } else if (state.error) {
    body = html`<div class="error-box" testid="compare-error">${state.error}</div>`;
  } else if (!state.runs) {
    body = html`<div class="loading">Loading runs…</div>`;
  } else {
    const runs = state.runs;
    const pick = (key) => runs.map((run) => ({ label: run.label, points: run[key] }));
    const maxEntropy = Math.max(...runs.map((run) => run.maxEntropy));
    const budgets = runs.map((run) => presetFacts(run.preset)?.max_high_level_steps ?? 0);
    const maxPath = Math.max(1, ...budgets, ...runs.flatMap((run) => run.pathLength.map((p) => p.y)));
    body = html`<div class="grid-2">
      <${PlotCard} title="Long-horizon success" sub="Success rate over all inverted-goal tasks at each evaluation.">
        <${OverlayChart} series=${pick("success")} yMax=${1.05} markers=${true} format=${(v) => `${Math.round(v * 100)}%`} xLabel="episode"
          testid="compare-success" empty="None of these runs has an evaluation yet." /><//>
      <${PlotCard} title="Path length" sub=${html`Mean sub-goals commanded per task (<span testid="path-budget">${budgetText(runs)}</span>).`}>
        <${OverlayChart} series=${pick("pathLength")} yMax=${maxPath * 1.05} markers=${true} format=${(v) => number(v, 1)} xLabel="episode"
          testid="compare-path-length" empty="None of these runs has an evaluation yet." /><//>
      <${PlotCard} title="Practice entropy" sub=${`Entropy of the goal-state visit density after each episode (bits; max ${number(maxEntropy)}).`}>
        <${OverlayChart} series=${pick("entropy")} yMax=${Math.max(maxEntropy, 0.5) * 1.08} format=${(v) => v.toFixed(1)} xLabel="episode"
          testid="compare-entropy" empty="None of these runs has a practice episode yet." /><//>
    </div>`;
  }
  return html`<div class="page-head"><div>
      <a class="crumb" href="#/runs">← Runs</a><h1>Compare runs</h1>
      <p class="subtitle">Runs ${ids.map((id) => `#${id}`).join(", ")}: one curve per run.</p></div></div>
    ${body}`;
}

export function mountCompare(root, { ids }) {
  const state = { runs: null, error: null, closed: false };
  root.replaceChildren();
  const draw = () => { if (!state.closed) render(html`<${ComparePage} ids=${ids} state=${state} />`, root); };
  draw();

  async function load() {
    if (ids.length < 2 || ids.length > MAX_COMPARED) return;
    try {
      const [runs] = await Promise.all([Promise.all(ids.map(series)), serverInfo()]);
      Object.assign(state, { runs, error: null });
    } catch (error) {
      state.error = error.message;
    }
    draw();
  }

  load();
  const soon = throttle(load, 1000);
  const concerns = (event) => event.type === "poll" || ids.includes(event.type === "run_status" ? event.id : event.run_id);
  return { onEvent: (event) => concerns(event) && soon(), close: () => { state.closed = true; render(null, root); } };
}
