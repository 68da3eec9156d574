// Preact + htm (web/vendor/, no build step): the live views are components, so a live update
// patches what changed and leaves every other node (a button under the pointer, a half-typed input,
// an open form, the focus) as it was. `testid` props become `data-testid`, as in dom.js.
import { Fragment, h, options, render } from "preact";
import { useEffect, useLayoutEffect, useMemo, useRef, useState } from "preact/hooks";
import htm from "htm";

const previous = options.vnode;
options.vnode = (vnode) => {
  const props = vnode.props;
  if (props && typeof vnode.type === "string" && props.testid !== undefined) {
    if (props.testid !== null) props["data-testid"] = props.testid;
    delete props.testid;
  }
  previous?.(vnode);
};

export const html = htm.bind(h);
export { Fragment, h, render, useEffect, useLayoutEffect, useMemo, useRef, useState };

/** A node built by hand (dom.js: the task graph's SVG, the query panel, the robot panel) inside a
 *  component: built anew only when `deps` (any JSON-able summary) changed; Preact never touches
 *  its children. `build(container)` returns the node or null (it may patch the container itself). */
export function Built({ build, deps, tag = "div", ...props }) {
  const ref = useRef(null);
  const serial = JSON.stringify(deps);
  useLayoutEffect(() => {
    const node = build(ref.current);
    if (node) ref.current.replaceChildren(node);
  }, [serial]);
  return h(tag, { ref, ...props });
}
