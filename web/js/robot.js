// A robot run's link and the robot's own reading, as the console shows them (app/robot: a robot behind
// `dbap robot serve`): the setup banner's reading, the robot-unreachable banner, the run page's Robot
// panel and its faults. The link changes about once a second (the `robot_link` event), so what shows it
// is built once and patched in place, text by text: a pointer on a button beside it keeps its click.
import { h, patchText } from "./dom.js";
import { counting, duration, isOpen, localTime, number, when } from "./format.js";

// The kitchen's slide cabinet moves in metres; its other elements turn (radians, shown bare).
const UNITS = { slider: " m" };
const LINK_TEXT = { connected: "connected", unreachable: "unreachable", closed: "closed" };

/** The robot's name as the run knows it: the link's, else the run's configuration. */
export function robotName(run) {
  return run.robot?.name ?? run.config.robot;
}

/** An empty list for the robot's reading of each element; `showReading` fills and patches it. */
export function readingList(testid) {
  return h("ul", { class: "reading", testid });
}

/** One item per element, "slider 0.02 m · closed", and with `target` (a setup's goal state) whether the
 *  element is as the setup wants it: "✓" or "✗ (wants open)". Only changed text is rewritten. */
export function showReading(list, robot, target = null) {
  const reading = robot?.reading ?? [];
  const names = reading.map((r) => r.element).join(",");
  if (list.dataset.elements !== names || !list.childElementCount) {
    list.dataset.elements = names;
    list.replaceChildren(...(reading.length
      ? reading.map((r) => h("li", { "data-element": r.element, testid: `reading-${r.element}` },
        h("span", { class: "reading-value" }), " ", h("span", { class: "reading-mark" })))
      : [h("li", { class: "reading-none", testid: "reading-none" }, "no reading: the robot does not answer")]));
  }
  reading.forEach((r, i) => {
    const item = list.children[i];
    patchText(item.firstChild, `${r.element} ${number(r.value)}${UNITS[r.element] ?? ""} · ${r.open ? "open" : "closed"}`);
    if (target === null || target === undefined) return;
    const wanted = isOpen(target, i);
    item.classList.toggle("ok", r.open === wanted);
    item.classList.toggle("bad", r.open !== wanted);
    patchText(item.lastChild, r.open === wanted ? "✓" : `✗ (wants ${wanted ? "open" : "closed"})`);
  });
}

/** The banner of a run whose robot does not answer: nothing to click but the run (its Pause and Stop
 *  still work there); the run reconnects by itself. */
export function unreachableBanner(run) {
  const since = run.robot_fault?.started_at ?? run.robot?.since;
  return h("section", { class: "robot-banner", role: "alert", testid: "robot-banner", "data-run-id": run.id },
    h("div", { class: "reset-icon robot-icon", "aria-hidden": "true" }, "⚡"),
    h("div", { class: "reset-text" },
      h("h2", {}, "Robot ", h("strong", { testid: "robot-banner-name" }, robotName(run)), " unreachable",
        since && [" since ", h("time", { datetime: since, title: new Date(since).toLocaleString(), testid: "robot-banner-since" }, localTime(since))],
        " — ", h("a", { href: `#/runs/${run.id}`, testid: "robot-banner-run" }, `run #${run.id}`), " waits and reconnects by itself"),
      h("p", {}, run.robot_fault?.reason && [h("span", { testid: "robot-banner-reason" }, run.robot_fault.reason), ". "],
        run.status === "paused" ? "The run is paused." : "Practice goes on once the robot answers again; Pause and Stop on the run's page still work.")));
}

const FACTS = [["Robot", "name"], ["Robot id", "robot_id"], ["Session", "session"], ["Link", "state"], ["Since", "since"],
  ["Round trip p50 / p99", "rtt"], ["Control rate", "rate"], ["Steps sent", "steps"], ["Address", "address"]];

/** The run page's Robot panel: built once; `show(robot)` patches it from the run or a robot_link event. */
export function robotPanel(run) {
  const values = Object.fromEntries(FACTS.map(([, key]) => [key, h("span", { testid: `robot-${key}` })]));
  const dot = h("span", { class: "link-dot", "aria-hidden": "true" });
  const reading = readingList("robot-reading");
  const node = h("div", { class: "robot-panel", testid: "robot-panel" },
    h("dl", { class: "robot-facts" }, FACTS.map(([label, key]) => h("div", {}, h("dt", {}, label),
      h("dd", {}, key === "state" && dot, values[key])))),
    h("div", { class: "robot-reading" }, h("span", { class: "label" }, "The robot reads now"), reading));
  const show = (robot) => {
    const link = robot ?? {};
    patchText(values.name, link.name ?? run.config.robot);
    patchText(values.robot_id, link.robot_id ? `${link.robot_id}${link.simulated ? " (simulated)" : ""}` : "—");
    patchText(values.session, link.session_id ? link.session_id.slice(0, 8) : "—");
    values.session.title = link.session_id ?? "";
    patchText(values.state, LINK_TEXT[link.state] ?? "no report yet");
    dot.dataset.state = link.state ?? "none";
    patchText(values.since, link.since ? localTime(link.since) : "—");
    values.since.title = link.since ? new Date(link.since).toLocaleString() : "";
    patchText(values.rtt, link.rtt_p50_ms === null || link.rtt_p50_ms === undefined ? "—"
      : `${number(link.rtt_p50_ms, 1)} / ${number(link.rtt_p99_ms, 1)} ms`);
    patchText(values.rate, link.control_rate_hz ? `${number(link.control_rate_hz, 1)} Hz` : "—");
    patchText(values.steps, link.steps === null || link.steps === undefined ? "—" : String(link.steps));
    patchText(values.address, link.address ?? "—");
    showReading(reading, robot);
  };
  show(run.robot);
  return { node, show };
}

/** How long the run waited on a fault: so far (counting) while it is open. */
function waited(fault) {
  const end = fault.resolved_at ? new Date(fault.resolved_at) : new Date();
  const seconds = (end - new Date(fault.started_at)) / 1000;
  return fault.resolved_at ? duration(seconds) : counting(seconds, true);
}

function faultRow(fault) {
  return h("tr", { testid: "fault-row" },
    h("td", {}, when(fault.started_at)),
    h("td", { class: "muted" }, fault.reason),
    h("td", { class: "num" }, fault.episode),
    h("td", {}, fault.aborted_episode === null ? "—" : `#${fault.aborted_episode} after ${fault.aborted_steps ?? "?"} steps`),
    h("td", { class: "num", testid: "fault-waited" }, waited(fault)),
    h("td", {}, fault.resolved_at ? fault.restarted ? "yes: a reset followed" : "no" : h("span", { class: "pill pill-waiting_for_robot" }, "waiting")));
}

/** The run's faults (GET /api/runs/{id}/faults, newest first). */
export function faultsTable(page) {
  if (!page.items.length) return h("div", { class: "empty small", testid: "faults-empty" }, "The robot has answered every call so far.");
  return h("div", { class: "table-scroll" }, h("table", { testid: "faults-table" },
    h("thead", {}, h("tr", {}, ["When", "What happened", "After episode", "Aborted episode", "Waited", "Restarted"].map((t) => h("th", {}, t)))),
    h("tbody", {}, page.items.map(faultRow))));
}
