// Tiny DOM helpers: build elements from data without innerHTML, so run names, labels and server
// messages can never inject markup. The live views are Preact trees (ui.js); these build what does
// not change under the operator's hand (the task graph, the form, the banners).

const SVG_NS = "http://www.w3.org/2000/svg";

function append(node, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : String(child));
  }
  return node;
}

function assign(node, props) {
  for (const [key, value] of Object.entries(props ?? {})) {
    if (value === null || value === undefined || value === false) continue;
    if (key.startsWith("on") && typeof value === "function") node.addEventListener(key.slice(2), value);
    else if (key === "testid") node.setAttribute("data-testid", value);
    else if (key === "value" && "value" in node) node.value = value;
    else if (key === "checked" || key === "disabled" || key === "selected") node[key] = Boolean(value);
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  return node;
}

/** An HTML element: h("button", {class: "btn", onclick}, "Reset done"). */
export function h(tag, props, ...children) {
  return append(assign(document.createElement(tag), props), children);
}

/** An SVG element, same call shape as h(). */
export function s(tag, props, ...children) {
  return append(assign(document.createElementNS(SVG_NS, tag), props), children);
}

/** Keyed children: `container` shows one child per item, in order. A child whose `key(item)` was shown
 *  before with the same `signature(item)` (any JSON-able summary of what it shows) is kept as it is,
 *  with its focus, hover and half-made click; only new or changed items are built anew. */
const keyedShown = new WeakMap();
export function keyed(container, items, key, signature, build) {
  const before = keyedShown.get(container) ?? new Map();
  const after = new Map();
  const nodes = items.map((item) => {
    const serial = JSON.stringify(signature(item));
    const old = before.get(key(item));
    const node = old?.serial === serial ? old.node : build(item);
    after.set(key(item), { node, serial });
    return node;
  });
  keyedShown.set(container, after);
  const same = nodes.length === container.childNodes.length && nodes.every((node, i) => container.childNodes[i] === node);
  if (!same) container.replaceChildren(...nodes);
}

/** Set a node's text only when it changed (a text node rewritten under the pointer is a new node). */
export function patchText(node, text) {
  if (node.textContent !== text) node.textContent = text;
}
