// The task graph as a picture (paper, "Task Sequencing via Graph Search"): nodes are goal states,
// a directed edge i → j is a transition seen in the demonstrations or in practice, drawn wider the
// more often it was seen. Columns hold goal states with the same number of open elements, so the
// all-closed state (where a human reset leaves the scene) sits on the left. With learned edge weights
// (config.graph_weights "learned") each edge is labelled with p̂, the posterior practice success its
// weight −log p̂ is made of (core/graph.py).
import { s } from "./dom.js";
import { goalLabel, isOpen } from "./format.js";

const PAD = 28;
const LINE_H = 18;
const RADIUS = 17;
const ARROWS = ["demo", "practice", "planned"];

function popcount(n) {
  let c = 0;
  for (let v = n; v; v >>= 1) c += v & 1;
  return c;
}

/** Node size and spacing: roomy labelled boxes for 1-2 elements, tighter ones for 3, numbered
 *  circles (labels in the tooltip) beyond; edges get thinner as the graph gets denser. */
function shape(k) {
  if (k <= 2) return { w: 190, h: 18 + LINE_H * k, box: true, colGap: 270, rowGap: 64, maxWidth: 5.5 };
  if (k === 3) return { w: 168, h: 16 + LINE_H * k, box: true, colGap: 215, rowGap: 30, maxWidth: 4 };
  return { w: 2 * RADIUS, h: 2 * RADIUS, box: false, colGap: 120, rowGap: 18, maxWidth: 2.2 };
}

function layout(n, k) {
  const { w, h, colGap, rowGap } = shape(k);
  const columns = Array.from({ length: k + 1 }, () => []);
  for (let g = 0; g < n; g++) columns[popcount(g)].push(g);
  const tallest = Math.max(...columns.map((c) => c.length));
  const height = PAD * 2 + tallest * h + (tallest - 1) * rowGap;
  const pos = [];
  columns.forEach((column, ci) => {
    const top = (height - (column.length * h + (column.length - 1) * rowGap)) / 2;
    column.forEach((g, ri) => {
      pos[g] = { x: PAD + w / 2 + ci * colGap, y: top + h / 2 + ri * (h + rowGap) };
    });
  });
  return { pos, width: PAD * 2 + w + k * colGap, height, w, h };
}

/** Where the segment from a node's centre towards `toward` leaves the node's outline. */
function exitPoint(c, toward, size, gap) {
  const dx = toward.x - c.x;
  const dy = toward.y - c.y;
  const len = Math.hypot(dx, dy) || 1;
  const t = size.box ? Math.min(size.w / 2 / Math.abs(dx || 1e-9), size.h / 2 / Math.abs(dy || 1e-9)) : RADIUS / len;
  return { x: c.x + dx * t + (dx / len) * gap, y: c.y + dy * t + (dy / len) * gap };
}

function edgePath(a, b, size) {
  const dx = b.x - a.x;
  const dy = b.y - a.y;
  const bend = 0.16; // both directions of a pair bend to their own side, so both stay visible
  const ctrl = { x: (a.x + b.x) / 2 - dy * bend, y: (a.y + b.y) / 2 + dx * bend };
  const p0 = exitPoint(a, ctrl, size, 2);
  const p1 = exitPoint(b, ctrl, size, 6);
  const mid = { x: 0.25 * p0.x + 0.5 * ctrl.x + 0.25 * p1.x, y: 0.25 * p0.y + 0.5 * ctrl.y + 0.25 * p1.y };
  return { d: `M${p0.x.toFixed(1)},${p0.y.toFixed(1)}Q${ctrl.x.toFixed(1)},${ctrl.y.toFixed(1)} ${p1.x.toFixed(1)},${p1.y.toFixed(1)}`, mid };
}

function onPath(path, source, target) {
  for (let i = 1; i < path.length; i++) if (path[i - 1] === source && path[i] === target) return true;
  return false;
}

/**
 * @param {object} run     the run (config.elements, goal_labels, current_state, commanded_goal)
 * @param {{source, target, demo_count, practice_count, in_graph, p_hat}[]} edges
 * @param {number[]} density  visit counts per goal state (ρ), may be empty
 * @param {number[]} path     goal states of a planned path to highlight, may be empty
 */
export function taskGraph(run, edges, density, path) {
  const k = run.config.elements.length;
  const n = 2 ** k;
  const size = shape(k);
  const { pos, width, height } = layout(n, k);
  const maxCount = Math.max(1, ...edges.map((e) => e.demo_count + e.practice_count));
  const maxDensity = Math.max(1, ...(density ?? []));
  const showCounts = k <= 2; // beyond, the counts are in each edge's tooltip
  const showSuccess = run.config.graph_weights === "learned" && k <= 3; // beyond, p̂ is in the tooltip

  const drawn = edges.filter((e) => e.source !== e.target && e.demo_count + e.practice_count > 0);
  const mids = drawn.map((e) => edgePath(pos[e.source], pos[e.target], size));
  const edgeEls = drawn.map((e, i) => {
    const total = e.demo_count + e.practice_count;
    const kind = onPath(path, e.source, e.target) ? "planned" : e.practice_count > 0 ? "practice" : "demo";
    const width = 1.25 + (size.maxWidth * Math.log1p(total)) / Math.log1p(maxCount);
    const success = e.p_hat === null || e.p_hat === undefined ? "" : `, p̂ ${e.p_hat.toFixed(2)}`;
    const title = `${goalLabel(run, e.source)} → ${goalLabel(run, e.target)}: ${e.demo_count} in demos, ${e.practice_count} in practice${success}${e.in_graph ? "" : " (not used by the planner)"}`;
    return s("g", { class: `edge edge-${kind}${e.in_graph ? "" : " off-graph"}`, testid: "graph-edge" },
      s("path", { d: mids[i].d, "stroke-width": width.toFixed(2), "marker-end": `url(#arrow-${kind})` }),
      s("title", {}, title));
  });
  // The edges' labels in a layer of their own above every edge, so no later edge draws over one.
  const labelEls = s("g", { class: "edge-labels", testid: "edge-labels" }, drawn.map((e, i) => {
    const { mid } = mids[i];
    const learned = showSuccess && e.p_hat !== null && e.p_hat !== undefined;
    return [showCounts && s("text", { class: "edge-count", x: mid.x, y: mid.y + 4, "text-anchor": "middle" },
      s("tspan", { class: "demo-count" }, e.demo_count), s("tspan", { class: "sep", dx: 4 }, "·"),
      s("tspan", { class: "practice-count", dx: 4 }, e.practice_count)),
    learned && s("text", { class: "edge-success", testid: "edge-p-hat", x: mid.x, y: mid.y + (showCounts ? 18 : 4),
      "text-anchor": "middle" }, `p̂ ${e.p_hat.toFixed(2)}`)];
  }));

  const nodeEls = Array.from({ length: n }, (_, g) => {
    const p = pos[g];
    const share = (density?.[g] ?? 0) / maxDensity;
    const classes = ["node", g === run.current_state && "current", g === run.commanded_goal && "commanded", path.includes(g) && "planned"];
    const tags = [g === run.current_state && "now", g === run.commanded_goal && "goal"].filter(Boolean);
    const body = size.box
      ? [s("rect", { x: p.x - size.w / 2, y: p.y - size.h / 2, width: size.w, height: size.h, rx: 10, style: `--share:${share.toFixed(3)}` }),
        goalLabel(run, g).split(" · ").map((line, i) =>
          s("text", { x: p.x, y: p.y - size.h / 2 + 9 + LINE_H * (i + 0.75), "text-anchor": "middle", class: isOpen(g, i) ? "open" : "closed" }, line))]
      : [s("circle", { cx: p.x, cy: p.y, r: RADIUS, style: `--share:${share.toFixed(3)}` }),
        s("text", { x: p.x, y: p.y + 4, "text-anchor": "middle" }, g)];
    return s("g", { class: classes.filter(Boolean).join(" "), testid: `graph-node-${g}` },
      body,
      tags.length && s("text", { class: "node-tag", x: p.x, y: p.y - size.h / 2 - 6, "text-anchor": "middle" }, tags.join(" · ")),
      s("title", {}, `${g}: ${goalLabel(run, g)} — visited ${density?.[g] ?? 0}×`));
  });

  return s("svg", { viewBox: `0 -8 ${width} ${height + 8}`, class: `task-graph ${size.box ? "" : "dense"}`, role: "img", testid: "task-graph",
    "aria-label": "task graph", style: `max-width:${width}px` },
    s("defs", {}, ARROWS.map((kind) => s("marker", { id: `arrow-${kind}`, class: `arrow arrow-${kind}`, viewBox: "0 0 10 10",
      refX: 8, refY: 5, markerWidth: 9, markerHeight: 9, markerUnits: "userSpaceOnUse", orient: "auto-start-reverse" },
    s("path", { d: "M0,0L10,5L0,10z" })))),
    edgeEls, labelEls, nodeEls);
}
