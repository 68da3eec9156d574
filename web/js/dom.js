// Tiny DOM helpers: build elements from data without innerHTML, so run names, labels and server
// messages can never inject markup.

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

/** Replace a container's content only when it changed, so live refreshes do not flicker or
 *  lose focus and scroll position. `key` is any JSON-able summary of what the content shows. */
const shown = new WeakMap();
export function swap(container, key, build) {
  const serial = JSON.stringify(key);
  if (shown.get(container) === serial) return;
  shown.set(container, serial);
  container.replaceChildren(build());
}
