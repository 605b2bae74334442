// Tiny DOM helpers: no framework, just elements with attributes and children.

type Child = Node | string | null | undefined | false;
type Attrs = Record<string, string | number | boolean | null | undefined | EventListener>;

export function h<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Attrs = {}, ...children: Child[]): HTMLElementTagNameMap[K] {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") e.addEventListener(k.slice(2), v as EventListener);
    else if (k === "class") e.className = String(v);
    else if (v === true) e.setAttribute(k, "");
    else e.setAttribute(k, String(v));
  }
  for (const c of children) if (c !== null && c !== undefined && c !== false) e.append(c);
  return e;
}

export function clear(e: Element, ...children: Child[]): void {
  e.replaceChildren(...(children.filter((c) => c !== null && c !== undefined && c !== false) as (Node | string)[]));
}

let ids = 0;
export function uid(prefix: string): string {
  ids += 1;
  return `${prefix}-${ids}`;
}

/** A labelled control: <label for=id>text</label> + the control. */
export function labelled(text: string, control: HTMLElement, hint?: string): HTMLElement {
  if (!control.id) control.id = uid("c");
  const wrap = h("div", { class: "control" }, h("label", { for: control.id }, text), control);
  if (hint) {
    const hid = `${control.id}-hint`;
    control.setAttribute("aria-describedby", hid);
    wrap.append(h("div", { class: "field-hint", id: hid }, hint));
  }
  return wrap;
}

/** Show a status line (role=status) message, with a kind for colour. */
export function say(target: HTMLElement, text: string, kind: "ok" | "error" | "info" = "info"): void {
  target.textContent = text;
  target.dataset.kind = kind;
}

/** Ask the operator to confirm ``question`` (a modal dialog); true when they agree. */
export function confirmed(question: string): boolean {
  return window.confirm(question);
}
