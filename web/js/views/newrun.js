// The "new run" form: a RunConfig (core/config.py) as a form. The server validates; its 422
// messages are shown beside the field they name.
import { api } from "../api.js";
import { h } from "../dom.js";
import { duration, plural } from "../format.js";
import { offerNotifications } from "../resets.js";
import { behindText, waitingBehind } from "./queue.js";

const ELEMENTS = ["slider", "cabinet", "knob", "microwave", "light"];
const PRESETS = {
  smoke: "smoke — seconds, a wiring check",
  quick: "quick — learns, 9-10 min",
  paper: "paper — the appendix's sizes, hours",
};
// What each preset costs, measured on this project's 2-core machine (README, "An operator's first ten
// minutes"): said until this server has finished a run of the preset, then what its runs took here.
const PRESET_COST = {
  smoke: "Finishes in seconds. Tiny networks, a few demonstrations and updates: it checks that demos, pretraining, "
    + "practice, resets and evaluation are wired together. Its policy does not learn (episodes miss, the entropy stays flat).",
  quick: "9-10 minutes on 2 idle cores for a first run (2.5-3 min of scripted play, 5 min of pretraining; 17 on one core); a few minutes "
    + "once the play and the pretrained policy of these elements and this seed are cached.",
  paper: "The paper appendix's network and batch sizes: hours on a CPU (about an hour of pretraining alone); "
    + "a GPU server runs it much faster.",
};
const RESET_POLICIES = {
  every: "every n episodes",
  on_demand: "on demand, when stuck",
};
const GRAPH_WEIGHTS = {
  unit: "unit edges (the paper)",
  learned: "learned from practice successes",
};
const ARM_HOME = {
  never: "never (the paper)",
  after_failure: "after a failed episode",
  always: "after every episode",
};
// The RL low level's learner (RunConfig.learner); "" sends null: the preset's.
const LEARNERS = {
  "": "the preset's (quick: IQL; paper: AWAC, the paper's)",
  awac: "AWAC (the paper)",
  iql: "IQL — implicit Q-learning",
  sac: "SAC fine-tuning, half-demo batches",
};
const SELECTORS = {
  graph_search: "graph search (DBAP, max-entropy practice)",
  random: "random goals",
  bc: "BC task selection",
  reset_controller: "reset controller",
};

function field(name, label, control, hint) {
  return h("div", { class: "field", "data-field": name },
    h("label", { for: `f-${name}` }, label), control,
    hint && h("p", { class: "hint" }, hint),
    h("p", { class: "field-error", testid: `error-${name}`, hidden: true }));
}

function select(name, options, value) {
  return h("select", { id: `f-${name}`, name, testid: `input-${name}` },
    Object.entries(options).map(([v, text]) => h("option", { value: v, selected: v === value }, text)));
}

function numberInput(name, value, min, max) {
  return h("input", { id: `f-${name}`, name, type: "number", value, min, max, step: 1, inputmode: "numeric", testid: `input-${name}` });
}

/** The robots this server declares (GET /api/robots, DBAP_ROBOTS) as the robot field's options, after
 *  the simulated kitchen that runs in the run's own worker (null, the default). */
async function fillRobots(robotSelect) {
  const robots = await api("/robots").catch(() => []);
  robotSelect.append(...robots.map((r) => h("option", { value: r.name }, `${r.name} — ${r.address}`)));
  const hint = robotSelect.closest("[data-field]").querySelector(".hint");
  if (!robots.length) hint.textContent = "This server declares no robot (DBAP_ROBOTS): runs practise in its simulated kitchen.";
}

/** The server's datasets (GET /api/datasets) as the dataset field's suggestions. */
async function fillDatasets(list) {
  const page = await api("/datasets?limit=1000").catch(() => ({ items: [] }));
  list.replaceChildren(...page.items.map((d) => h("option", { value: d.name })));
}

export function mountNewRun(root) {
  const datasetList = h("datalist", { id: "f-dataset-list", testid: "dataset-options" });
  fillDatasets(datasetList);
  const elementBoxes = ELEMENTS.map((e, i) => h("label", { class: "check" },
    h("input", { type: "checkbox", name: "elements", value: e, checked: i < 2, testid: `element-${e}` }), e));
  const form = h("form", { class: "card form", testid: "new-run-form", novalidate: true },
    h("div", { class: "form-error", testid: "form-error", hidden: true }),
    h("div", { class: "field", "data-field": "elements" },
      h("span", { class: "label" }, "Elements"),
      h("div", { class: "checks", id: "f-elements" }, elementBoxes),
      h("p", { class: "hint" }, "Articulated parts of the kitchen to practise with; n elements give 2ⁿ goal states."),
      h("p", { class: "field-error", testid: "error-elements", hidden: true })),
    h("div", { class: "grid-3" },
      field("reset_policy", "Human resets", select("reset_policy", RESET_POLICIES, "every"),
        "Every n episodes is the paper's. On demand asks only when practice is stuck: no goal is reachable, every first step failed 5 times in a row, the scene is off, or after 200 episodes."),
      field("graph_weights", "Task-graph weights", select("graph_weights", GRAPH_WEIGHTS, "unit"),
        "Learned: plans avoid the edges practice keeps failing at."),
      field("arm_home", "Arm home", select("arm_home", ARM_HOME, "never"),
        "The robot drives its own arm home (no human, the scene stays) after these episodes and test-time sub-goals.")),
    h("div", { class: "grid-3" },
      field("reset_every", "Reset every", numberInput("reset_every", 10, 1, 10000), "Episodes between human resets, when they come every n episodes (the paper's n)."),
      field("episodes", "Episodes", numberInput("episodes", 200, 1, 100000), "Practice episodes after pretraining."),
      field("seed", "Seed", numberInput("seed", 0, 0, 2 ** 31 - 1), "Demonstrations, networks and environment noise.")),
    h("div", { class: "grid-3" },
      field("preset", "Preset", select("preset", PRESETS, "quick"), h("span", { testid: "preset-cost" })),
      field("selector", "Practice goal selector", select("selector", SELECTORS, "graph_search")),
      field("learner", "Learner", select("learner", LEARNERS, ""),
        "Pretrains the policy and keeps training it in practice (docs/agents.md).")),
    h("div", { class: "grid-2" },
      field("robot", "Robot", select("robot", { "": "simulated kitchen (this server)" }, ""),
        "A robot served by dbap robot serve and declared in this server's settings; on a real robot you set each evaluation task's scene when asked."),
      h("label", { class: "check toggle", "data-field": "auto_setup", hidden: true },
        h("input", { type: "checkbox", name: "auto_setup", testid: "input-auto_setup" }),
        h("span", {}, h("strong", {}, "Auto setup (simulated robot only)"),
          h("span", { class: "hint" }, " — a simulated robot arranges each evaluation task's start state itself; a real robot's you always set.")))),
    field("dataset", "Demonstrations file (optional)",
      h("input", { id: "f-dataset", name: "dataset", type: "text", list: "f-dataset-list", placeholder: "leave empty to generate them with the scripted demonstrator", testid: "input-dataset" }),
      "A file in the server's datasets folder (.npz, Minari or D4RL hdf5), by its name there."),
    datasetList,
    h("label", { class: "check toggle", "data-field": "auto_reset" },
      h("input", { type: "checkbox", name: "auto_reset", testid: "input-auto_reset" }),
      h("span", {}, h("strong", {}, "Acknowledge resets automatically"),
        h("span", { class: "hint" }, " — for unattended simulation runs; each one is still recorded."))),
    h("p", { class: "summary", testid: "resets-estimate" }),
    h("p", { class: "info-box queue-note", testid: "form-queue-note", hidden: true }),
    h("div", { class: "form-actions" },
      h("a", { class: "btn", href: "#/runs" }, "Cancel"),
      h("button", { class: "btn btn-primary", type: "submit", testid: "start-run" }, "Start run")));

  const robotSelect = form.querySelector('select[name="robot"]');
  fillRobots(robotSelect);
  const autoSetup = form.querySelector('[data-field="auto_setup"]');
  robotSelect.addEventListener("change", () => (autoSetup.hidden = !robotSelect.value)); // a robot is picked: it may set up by itself
  const estimate = form.querySelector('[data-testid="resets-estimate"]');
  const cost = form.querySelector('[data-testid="preset-cost"]');
  const resetEvery = form.querySelector('input[name="reset_every"]');
  const resetEveryHint = resetEvery.closest("[data-field]").querySelector(".hint");
  const everyHint = resetEveryHint.textContent;
  let measured = {}; // GET /api/estimates: what each preset's demos and pretraining took on this machine
  const updateEstimate = () => {
    const onDemand = form.querySelector('select[name="reset_policy"]').value === "on_demand";
    resetEvery.disabled = onDemand; // on demand has no schedule: the run asks when it is stuck
    resetEveryHint.textContent = onDemand ? "Not used with resets on demand." : everyHint;
    const { episodes, reset_every: every, auto_reset: auto, preset, reset_policy: policy } = readConfig(form);
    cost.textContent = measured[preset] ? measuredCost(measured[preset]) : PRESET_COST[preset];
    const who = auto ? "acknowledged automatically" : "for you to do";
    estimate.textContent = policy === "on_demand"
      ? `Resets ${who} only when practice is stuck, each with its reason.`
      : episodes > 0 && every > 0 ? resetsEstimate(episodes, every, auto) : "";
  };
  form.addEventListener("input", (event) => {
    clearError(event.target.closest("[data-field]")); // a field changed: its old error no longer holds
    updateEstimate();
  });
  pairArmHome(form);
  updateEstimate();
  api("/estimates").then((answer) => {
    measured = answer.presets;
    updateEstimate();
  }).catch(() => {}); // the constants stand
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    submit(form);
  });
  const queueNote = form.querySelector('[data-testid="form-queue-note"]');
  const showQueue = async () => {
    const text = behindText(await waitingBehind(), "A new run");
    queueNote.textContent = text ?? "";
    queueNote.hidden = !text;
  };
  showQueue().catch(() => {});

  root.replaceChildren(
    h("div", { class: "page-head" },
      h("div", {}, h("a", { class: "crumb", href: "#/runs" }, "← Runs"), h("h1", {}, "New practice run"),
        h("p", { class: "subtitle" }, "Pretrain on demonstrations, then practise autonomously, asking for a human reset every few episodes."))),
    form);
  form.querySelector('input[name="reset_every"]').focus();
  // whether a run started now waits: refreshed as runs start and end, never touching the fields
  const QUEUE_EVENTS = new Set(["run_status", "run_deleted", "poll"]);
  let timer = null;
  return { onEvent: (event) => {
    if (!QUEUE_EVENTS.has(event.type) || timer) return;
    timer = setTimeout(() => { timer = null; showQueue().catch(() => {}); }, 1000);
  } };
}

/** Choosing resets on demand picks "Arm home: after a failed episode" with it, unless the operator chose
 *  the arm home themselves: on demand alone asked for more humans than a reset every 50 episodes
 *  (its stuck-at-home and hand-outside-the-workspace calls are what the robot can undo by itself), with
 *  the arm driven home fewer (README, "Human resets on demand"). Back to every n, the pick is undone. */
function pairArmHome(form) {
  const policy = form.querySelector('select[name="reset_policy"]');
  const armHome = form.querySelector('select[name="arm_home"]');
  const unpaired = armHome.value;
  const note = h("p", { class: "hint", testid: "arm-home-paired", hidden: true },
    "Chosen with resets on demand: alone, on demand asked for more humans than a reset every 50 episodes.");
  armHome.after(note);
  let chosen = false;  // the operator picked the arm home themselves
  armHome.addEventListener("change", () => {
    chosen = true;
    note.hidden = true;
  });
  policy.addEventListener("change", () => {
    if (chosen) return;
    note.hidden = policy.value !== "on_demand";
    armHome.value = note.hidden ? unpaired : "after_failure";
  });
}

/** "On this machine: 10 min of scripted play and 9 min of pretraining before practice (the median of
 *  runs #2, #3); a few minutes once they are cached." */
function measuredCost({ demos_s: demos, pretraining_s: pretraining, runs }) {
  const parts = [demos !== null && `${duration(demos)} of scripted play`, pretraining !== null && `${duration(pretraining)} of pretraining`].filter(Boolean);
  const which = runs.length === 1 ? `run #${runs[0]}` : `the median of runs ${runs.map((id) => `#${id}`).join(", ")}`;
  return `On this machine: ${parts.join(" and ")} before practice starts (${which}); a few minutes once the play `
    + "and the pretrained policy of these elements and this seed are cached.";
}

function clearError(fieldBox) {
  if (!fieldBox) return;
  fieldBox.classList.remove("invalid");
  for (const el of fieldBox.querySelectorAll(".field-error")) {
    el.hidden = true;
    el.textContent = "";
  }
}

/** The resets the loop asks for (core/practice.py): one before every episode that follows `every`
 *  episodes without a reset; none at the start, none after the last episode. */
function resetsEstimate(episodes, every, auto) {
  const resets = Math.floor((episodes - 1) / every);
  return `${plural(resets, "human reset")} ${auto ? "acknowledged automatically" : "for you to do"} over `
    + `${plural(episodes, "episode")} (after every ${every}, not after the last), and one more whenever practice gets stuck.`;
}

function readConfig(form) {
  const data = new FormData(form);
  const int = (name) => (data.get(name) === "" ? null : Number(data.get(name)));
  return {
    elements: data.getAll("elements"),
    reset_every: form.querySelector('input[name="reset_every"]').disabled ? undefined : int("reset_every"),
    reset_policy: data.get("reset_policy"),
    graph_weights: data.get("graph_weights"),
    arm_home: data.get("arm_home"),
    episodes: int("episodes"),
    seed: int("seed"),
    preset: data.get("preset"),
    selector: data.get("selector"),
    learner: data.get("learner") || null,
    auto_reset: data.get("auto_reset") === "on",
    robot: data.get("robot") || null,
    auto_setup: Boolean(data.get("robot")) && data.get("auto_setup") === "on",
    dataset: data.get("dataset").trim() || null,
  };
}

function showErrors(form, errors) {
  for (const el of form.querySelectorAll(".field-error, .form-error")) {
    el.hidden = true;
    el.textContent = "";
  }
  for (const el of form.querySelectorAll(".invalid")) el.classList.remove("invalid");
  for (const error of errors) {
    // a refusal of the whole request that names its field ("robot: robot 'x' is not declared …") goes under it
    const named = !error.field && error.message.match(/^(\w+): (.*)$/s);
    const { field, message } = named && form.querySelector(`[data-testid="error-${named[1]}"]`) ? { field: named[1], message: named[2] } : error;
    const slot = field && form.querySelector(`[data-testid="error-${field}"]`);
    const target = slot ?? form.querySelector('[data-testid="form-error"]');
    target.textContent = target.textContent ? `${target.textContent} ${message}` : field && !slot ? `${field}: ${message}` : message;
    target.hidden = false;
    slot?.closest("[data-field]")?.classList.add("invalid");
  }
  form.querySelector(".invalid input, .invalid select")?.focus();
}

async function submit(form) {
  const button = form.querySelector('[type="submit"]');
  button.disabled = true;
  button.textContent = "Starting…";
  try {
    const run = await api("/runs", { method: "POST", body: readConfig(form) });
    const asks = [!run.config.auto_reset && "human resets", run.config.robot && !run.config.auto_setup && "scene setups"].filter(Boolean);
    if (asks.length) offerNotifications(run.id, asks.join(" and ")); // it will ask for the operator
    location.hash = `#/runs/${run.id}`;
  } catch (error) {
    showErrors(form, error.fieldErrors);
    button.disabled = false;
    button.textContent = "Start run";
  }
}
