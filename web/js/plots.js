// Line plots as plain SVG: the practice entropy curve (with its ceiling log2 n, the entropy of a
// uniform density over the n goal states — the paper's Algorithm 1 objective) and the long-horizon
// success rate over evaluations. A few hundred points need no chart library.
import { h, s } from "./dom.js";

const W = 560;
const H = 220;
const M = { left: 46, right: 18, top: 16, bottom: 34 };
const MAX_POINTS = 600; // more than the plot has pixels for

function niceStep(span, count) {
  const raw = span / Math.max(1, count);
  const power = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 2.5, 5, 10].map((m) => m * power).find((step) => step >= raw) ?? raw;
}

function ticks(min, max, count, integer) {
  let step = niceStep(max - min || 1, count);
  if (integer) step = Math.max(1, Math.round(step));
  const out = [];
  for (let v = Math.ceil(min / step) * step; v <= max + 1e-9; v += step) out.push(Number(v.toFixed(6)));
  return out;
}

/** Keep every k-th point (and the last) so the path stays light on long runs. */
function thin(points) {
  if (points.length <= MAX_POINTS) return points;
  const k = Math.ceil(points.length / MAX_POINTS);
  return points.filter((_, i) => i % k === 0 || i === points.length - 1);
}

/** The axes of a plot over x in [xMin, xMax] and y in [0, yMax]: scales, grid, ticks, label. */
function axes(xMin, xMax, yMax, format, xLabel) {
  const x = (v) => M.left + ((v - xMin) / (xMax - xMin)) * (W - M.left - M.right);
  const y = (v) => H - M.bottom - (v / yMax) * (H - M.top - M.bottom);
  const nodes = [
    ticks(0, yMax, 4, false).map((v) => s("g", { class: "grid" },
      s("line", { x1: M.left, x2: W - M.right, y1: y(v), y2: y(v) }),
      s("text", { x: M.left - 8, y: y(v) + 4, "text-anchor": "end" }, format(v)))),
    ticks(xMin, xMax, 6, true).map((v) => s("text", { class: "tick", x: x(v), y: H - M.bottom + 16, "text-anchor": "middle" }, v)),
    s("text", { class: "axis-label", x: W - M.right, y: H - 4, "text-anchor": "end" }, xLabel)];
  return { x, y, nodes };
}

const pathOf = (data, x, y) => data.map((p, i) => `${i ? "L" : "M"}${x(p.x).toFixed(1)},${y(p.y).toFixed(1)}`).join("");

/**
 * @param {object} o
 * @param {{x: number, y: number}[]} o.points
 * @param {number} o.yMax        top of the y axis
 * @param {{y: number, label: string}} [o.reference]  a dashed horizontal line
 * @param {(y: number) => string} o.format  y values as text
 */
export function lineChart({ points, yMax, reference, format, xLabel, testid, empty, markers = false }) {
  if (!points.length) return h("div", { class: "plot-empty", testid }, empty);
  const data = thin(points);
  const xMin = Math.min(0, data[0].x);
  const { x, y, nodes } = axes(xMin, Math.max(data[data.length - 1].x, xMin + 1), yMax, format, xLabel);
  const line = pathOf(data, x, y);
  const area = `${line}L${x(data[data.length - 1].x).toFixed(1)},${y(0)}L${x(data[0].x).toFixed(1)},${y(0)}Z`;
  const last = data[data.length - 1];
  return s("svg", { viewBox: `0 0 ${W} ${H}`, class: "plot", role: "img", testid, "aria-label": xLabel },
    nodes,
    reference && s("g", { class: "reference" },
      s("line", { x1: M.left, x2: W - M.right, y1: y(reference.y), y2: y(reference.y) }),
      s("text", { x: M.left + 8, y: y(reference.y) - 6 }, reference.label)),
    s("path", { class: "area", d: area }),
    s("path", { class: "line", d: line }),
    markers && data.map((p) => s("circle", { class: "marker", cx: x(p.x), cy: y(p.y), r: 3.5 },
      s("title", {}, `episode ${p.x}: ${format(p.y)}`))),
    s("circle", { class: "last", cx: x(last.x), cy: y(last.y), r: 5 }),
    s("text", { class: "last-label", x: Math.min(x(last.x), W - M.right - 4), y: y(last.y) - 10,
      "text-anchor": x(last.x) > W - 80 ? "end" : "middle" }, format(last.y)));
}

/** Several runs' curves on one pair of axes, each in its own colour (series-0 … series-5 in
 *  style.css), with a legend naming them; a series without points is named and left out. */
export function overlayChart({ series, yMax, format, xLabel, testid, empty, markers = false }) {
  const drawn = series.map((one, i) => ({ ...one, data: thin(one.points), colour: `series-${i}` })).filter((one) => one.data.length);
  if (!drawn.length) return h("div", { class: "plot-empty", testid }, empty);
  const xMin = Math.min(0, ...drawn.map((one) => one.data[0].x));
  const xMax = Math.max(xMin + 1, ...drawn.map((one) => one.data[one.data.length - 1].x));
  const { x, y, nodes } = axes(xMin, xMax, yMax, format, xLabel);
  return h("figure", { class: "overlay", testid },
    s("svg", { viewBox: `0 0 ${W} ${H}`, class: "plot", role: "img", "aria-label": xLabel },
      nodes,
      drawn.map((one) => s("g", { class: one.colour, testid: "overlay-series" },
        s("path", { class: "line", d: pathOf(one.data, x, y) }),
        markers && one.data.map((p) => s("circle", { class: "marker", cx: x(p.x), cy: y(p.y), r: 3 },
          s("title", {}, `${one.label}, episode ${p.x}: ${format(p.y)}`)))))),
    h("figcaption", { class: "legend" }, series.map((one, i) => h("span", { class: `lg series-${i}` },
      one.points.length ? one.label : `${one.label} (no data yet)`))));
}
