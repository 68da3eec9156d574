// The long-horizon query (paper, Section 6 evaluation, on demand): pick a start and a goal state,
// see the sub-goal path the task graph plans now, and execute it in simulation with the run's
// current policy — a server-side job this panel polls until it is done.
import { api } from "../api.js";
import { h } from "../dom.js";
import { goalCount, goalLabel } from "../format.js";

const POLL_MS = 700;

function pathChips(run, path, testid) {
  return h("ol", { class: "path", testid },
    path.map((g) => h("li", { title: goalLabel(run, g) }, h("span", { class: "path-id" }, g), goalLabel(run, g))));
}

/**
 * @param {() => object} getRun   the latest run (labels change once the run is built)
 * @param {(path: number[]) => void} onPlan  highlight a planned path in the task graph
 * @param {boolean} executable  whether the run has a policy to execute with (else only planning is offered)
 */
export function queryPanel(getRun, onPlan, executable) {
  const run = getRun();
  const n = goalCount(run);
  const options = (selected) => Array.from({ length: n }, (_, g) => h("option", { value: g, selected: g === selected }, `${g} · ${goalLabel(run, g)}`));
  const start = h("select", { testid: "query-start", "aria-label": "start state" }, options(0));
  const goal = h("select", { testid: "query-goal", "aria-label": "goal state" }, options(n - 1));
  const out = h("div", { class: "query-out", testid: "query-result", "aria-live": "polite" },
    h("p", { class: "muted" }, "Plan a path from any goal state to any other over the task graph as it is now."));
  const planBtn = h("button", { class: "btn", type: "button", testid: "plan-button" }, "Plan path");
  const runBtn = h("button", { class: "btn btn-primary", type: "button", testid: "execute-button" }, "Execute in simulation");
  const body = () => ({ start: Number(start.value), goal: Number(goal.value) });
  const busy = (on) => { planBtn.disabled = on; runBtn.disabled = on; };

  const fail = (error) => {
    out.replaceChildren(h("p", { class: "error-text", testid: "query-error" }, error.message));
    onPlan([]);
  };

  planBtn.addEventListener("click", async () => {
    busy(true);
    try {
      const plan = await api(`/runs/${run.id}/plan`, { method: "POST", body: body() });
      const path = [plan.start, ...plan.subgoals];
      out.replaceChildren(h("p", { class: "muted" }, plan.path_length ? `${plan.path_length} sub-goal(s) to command:` : "Start and goal are the same state."),
        pathChips(getRun(), path, "plan-path"));
      onPlan(path);
    } catch (error) {
      fail(error);
    }
    busy(false);
  });

  runBtn.addEventListener("click", async () => {
    busy(true);
    out.replaceChildren(h("p", { class: "running-text" }, h("span", { class: "spinner" }), "Running in simulation with the current policy…"));
    try {
      let job = await api(`/runs/${run.id}/long-horizon`, { method: "POST", body: body() });
      while (job.status === "queued" || job.status === "running") {
        await new Promise((resolve) => setTimeout(resolve, POLL_MS));
        job = await api(`/runs/${run.id}/long-horizon/${job.id}`);
      }
      if (job.status === "failed") throw new Error(job.error ?? "the simulation failed");
      out.replaceChildren(
        h("p", { class: job.success ? "outcome ok" : "outcome bad", testid: "query-outcome" },
          job.success ? "✓ Reached the goal" : "✗ Did not reach the goal",
          h("span", { class: "muted", testid: "query-commanded" }, ` · ${job.subgoals.length} sub-goal(s) commanded`)),
        h("p", { class: "muted" }, "Goal states visited:"), pathChips(getRun(), job.path, "executed-path"));
      onPlan(job.path);
    } catch (error) {
      fail(error);
    }
    busy(false);
  });

  return h("div", { class: "query" },
    h("div", { class: "query-form" },
      h("label", {}, h("span", { class: "label" }, "From"), start),
      h("label", {}, h("span", { class: "label" }, "To"), goal)),
    h("div", { class: "query-actions" }, planBtn, executable
      ? runBtn : h("span", { class: "muted", testid: "execute-unavailable" }, "Executing needs the pretrained policy.")),
    out);
}
