// Accessible tabs (WAI-ARIA tabs pattern: arrow keys move between tabs, Enter/Space or focus selects).
// Each panel gets a "tab-shown" or "tab-hidden" event when its tab is selected or left, so a costly
// panel (the 3D view) can stop its work while hidden.
import { h } from "./dom";

export function tabs(label: string, items: { id: string; title: string; panel: HTMLElement }[]): HTMLElement {
  const list = h("div", { role: "tablist", "aria-label": label, class: "tablist" });
  const panels = h("div", { class: "tabpanels" });
  const buttons: HTMLButtonElement[] = [];
  let current = -1;
  const select = (i: number, focus = false) => {
    buttons.forEach((b, k) => {
      b.setAttribute("aria-selected", String(k === i));
      b.tabIndex = k === i ? 0 : -1;
      items[k].panel.parentElement!.hidden = k !== i;
    });
    if (i !== current) {
      if (current >= 0) items[current].panel.dispatchEvent(new Event("tab-hidden"));
      current = i;
      items[i].panel.dispatchEvent(new Event("tab-shown"));
    }
    if (focus) buttons[i].focus();
  };
  items.forEach((item, i) => {
    const b = h("button", { type: "button", role: "tab", id: `tab-${item.id}`, "aria-controls": `tabpanel-${item.id}` }, item.title);
    b.addEventListener("click", () => select(i));
    b.addEventListener("keydown", (e) => {
      const k = (e as KeyboardEvent).key;
      if (k === "ArrowRight" || k === "ArrowLeft") {
        e.preventDefault();
        select((i + (k === "ArrowRight" ? 1 : items.length - 1)) % items.length, true);
      }
    });
    buttons.push(b);
    list.append(b);
    panels.append(h("div", { role: "tabpanel", id: `tabpanel-${item.id}`, "aria-labelledby": `tab-${item.id}`, tabindex: "0" }, item.panel));
  });
  const root = h("div", { class: "tabs" }, list, panels);
  select(0);
  return root;
}
