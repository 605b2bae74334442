// Named parameter sets of the chosen rig (GET/PUT/DELETE /api/rigs/{id}/paramsets): save what the rig runs
// under a name, load one back (the caller applies it through the normal retune or switch), delete one,
// and export them all as JSON.
import type { components } from "../api/schema";
import { act, type Context } from "../context";
import { confirmed, h, labelled } from "../dom";

type ParamSet = components["schemas"]["ParamSetOut"];

export class ParamSets {
  readonly element: HTMLElement;
  private list: HTMLSelectElement;
  private name: HTMLInputElement;
  private exportLink: HTMLAnchorElement;
  private sets: ParamSet[] = [];
  private loadedFor = "";

  constructor(
    private ctx: Context,
    private out: HTMLElement,
    private apply: (controller: string, params: Record<string, unknown>) => Promise<void>,
  ) {
    this.list = h("select", { id: "paramset-select" });
    this.name = h("input", { id: "paramset-name", type: "text", autocomplete: "off", maxlength: "64", placeholder: "name" });
    const save = h("button", { type: "button", id: "paramset-save" }, "Save");
    const load = h("button", { type: "button", id: "paramset-load" }, "Load");
    const remove = h("button", { type: "button", id: "paramset-delete" }, "Delete");
    this.exportLink = h("a", { id: "paramset-export", download: "paramsets.json" }, "Export JSON");
    save.addEventListener("click", () => void this.save());
    load.addEventListener("click", () => void this.load());
    remove.addEventListener("click", () => void this.remove());
    this.element = h(
      "details",
      { class: "paramsets" },
      h("summary", {}, "Named parameter sets"),
      h("div", { class: "field-row" }, labelled("Save as", this.name), save),
      h("div", { class: "field-row" }, labelled("Saved sets", this.list), load, remove, this.exportLink),
    );
    ctx.on("status", (s) => {
      const key = `${s.id}:${s.controller.name}`;
      if (key !== this.loadedFor) {
        this.loadedFor = key;
        void this.refresh();
      }
    });
  }

  /** The rig's sets: those of the active controller first, then the others. */
  private async refresh(select?: string): Promise<void> {
    const s = this.ctx.status;
    if (!s) return;
    this.exportLink.href = `/api/rigs/${encodeURIComponent(s.id)}/paramsets`;
    this.exportLink.download = `paramsets-${s.id}.json`;
    try {
      this.sets = await this.ctx.api.call("get", "/api/rigs/{rig_id}/paramsets", { path: { rig_id: s.id } });
    } catch {
      this.sets = [];
    }
    const ordered = [...this.sets].sort((a, b) => Number(b.controller === s.controller.name) - Number(a.controller === s.controller.name));
    this.list.replaceChildren(
      ...(ordered.length ? [] : [h("option", { value: "" }, "(none saved)")]),
      ...ordered.map((p) => h("option", { value: p.name }, `${p.name} — ${p.controller}, ${p.who}, ${new Date(p.created).toLocaleString()}`)),
    );
    if (select) this.list.value = select;
  }

  private async save(): Promise<void> {
    const s = this.ctx.status;
    const name = this.name.value.trim();
    if (!s) return;
    if (!name) {
      this.out.dataset.kind = "error";
      this.out.textContent = "Save refused: give the set a name.";
      return;
    }
    if (this.sets.some((p) => p.name === name) && !confirmed(`Replace the saved set ${name}?`)) return;
    const r = await act(this.out, `Save ${s.controller.name} parameters as ${name}`, () =>
      this.ctx.api.call("put", "/api/rigs/{rig_id}/paramsets/{name}", { path: { rig_id: s.id, name }, body: { controller: s.controller.name, params: s.controller.params } }),
    );
    if (r) await this.refresh(name);
  }

  private async load(): Promise<void> {
    const set = this.sets.find((p) => p.name === this.list.value);
    if (set) await this.apply(set.controller, set.params);
  }

  private async remove(): Promise<void> {
    const name = this.list.value;
    const id = this.ctx.rigId;
    if (!id || !name || !confirmed(`Delete the saved set ${name}?`)) return;
    const r = await act(this.out, `Delete ${name}`, () => this.ctx.api.call("delete", "/api/rigs/{rig_id}/paramsets/{name}", { path: { rig_id: id, name } }));
    if (r) await this.refresh();
  }
}
