// Compare runs: 2–6 runs' long-horizon success, path length and practice entropy, each metric on
// one plot with a curve per run (#/compare?runs=1,2,3). The runs list picks them.
import { api } from "../api.js";
import { h, swap } from "../dom.js";
import { number } from "../format.js";
import { throttle } from "../live.js";
import { overlayChart } from "../plots.js";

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
    id, label: `#${id} · ${run.name ?? `${cfg.elements.join("+")} · ${cfg.preset}`} · seed ${cfg.seed}`, maxEntropy: density.max_entropy,
    success: evaluations.items.map((e) => ({ x: e.episode, y: e.success_rate })),
    pathLength: evaluations.items.map((e) => ({ x: e.episode, y: e.path_length })),
    entropy: density.episodes.map((episode, i) => ({ x: episode, y: density.entropy[i] })),
  };
}

function plotCard(title, sub, chart) {
  return h("section", { class: "card" }, h("h2", { class: "card-title" }, title), h("p", { class: "card-sub" }, sub), chart);
}

export function mountCompare(root, { ids }) {
  const body = h("div", {}, h("div", { class: "loading" }, "Loading runs…"));
  root.replaceChildren(
    h("div", { class: "page-head" }, h("div", {},
      h("a", { class: "crumb", href: "#/runs" }, "← Runs"),
      h("h1", {}, "Compare runs"),
      h("p", { class: "subtitle" }, `Runs ${ids.map((id) => `#${id}`).join(", ")}: one curve per run.`))),
    body);

  async function load() {
    if (ids.length < 2 || ids.length > MAX_COMPARED) {
      body.replaceChildren(h("div", { class: "error-box", testid: "compare-error" },
        `Pick 2 to ${MAX_COMPARED} runs to compare (this address names ${ids.length}).`));
      return;
    }
    let runs;
    try {
      runs = await Promise.all(ids.map(series));
    } catch (error) {
      swap(body, { error: error.message }, () => h("div", { class: "error-box", testid: "compare-error" }, error.message));
      return;
    }
    const pick = (key) => runs.map((run) => ({ label: run.label, points: run[key] }));
    const maxEntropy = Math.max(...runs.map((run) => run.maxEntropy));
    const maxPath = Math.max(6, ...runs.flatMap((run) => run.pathLength.map((p) => p.y)));
    swap(body, runs, () => h("div", { class: "grid-2" },
      plotCard("Long-horizon success", "Success rate over all inverted-goal tasks at each evaluation.", overlayChart({
        series: pick("success"), yMax: 1.05, markers: true, format: (v) => `${Math.round(v * 100)}%`, xLabel: "episode",
        testid: "compare-success", empty: "None of these runs has an evaluation yet." })),
      plotCard("Path length", "Mean sub-goals commanded per task (a failed task counts the budget, 6).", overlayChart({
        series: pick("pathLength"), yMax: maxPath * 1.05, markers: true, format: (v) => number(v, 1), xLabel: "episode",
        testid: "compare-path-length", empty: "None of these runs has an evaluation yet." })),
      plotCard("Practice entropy", `Entropy of the goal-state visit density after each episode (bits; max ${number(maxEntropy)}).`, overlayChart({
        series: pick("entropy"), yMax: Math.max(maxEntropy, 0.5) * 1.08, format: (v) => v.toFixed(1), xLabel: "episode",
        testid: "compare-entropy", empty: "None of these runs has a practice episode yet." }))));
  }

  load();
  const soon = throttle(load, 1000);
  const concerns = (event) => event.type === "poll" || ids.includes(event.type === "run_status" ? event.id : event.run_id);
  return { onEvent: (event) => concerns(event) && soon() };
}
