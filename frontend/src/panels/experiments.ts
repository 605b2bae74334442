// Experiments: one controller or several in turn (each with its parameters and table label), set points
// and repeats; a progress bar while it runs; the results table of
// means and standard deviations (Tables 7.2-7.7); run overlays across experiments; CSV and .mat exports;
// a chosen run replayed on a model and its power spectral density.
import type { components } from "../api/schema";
import { ApiError } from "../api/client";
import { controllersPart, duplicateLabels, groupRows, runLabel, runPhase, specLabels, splitErrors, type ControllerEntry } from "../experiments/spec";
import { act, setHold, type Context } from "../context";
import { h, labelled } from "../dom";
import { parseNumber, SchemaForm } from "../form/schema-form";
import { Chart, PALETTE } from "../scope/chart";
import { finerUnit, fmt, fmtLength, humanise, lengthFactor, lengthLabel } from "../units";
import { ReplayView } from "./replay";
import { SpectrumView } from "./spectrum";

type Experiment = components["schemas"]["ExperimentOut"];
type Detail = components["schemas"]["ExperimentDetail"];
type Run = components["schemas"]["RunOut"];

/** A run's CSV (``t [s],position [m],...``) as columns by name (units stripped). */
export function parseTraceCsv(text: string): Record<string, number[]> {
  const lines = text.trim().split(/\r?\n/);
  const names = lines[0].split(",").map((s) => s.replace(/\s*\[.*\]\s*$/, "").trim());
  const cols: Record<string, number[]> = Object.fromEntries(names.map((n) => [n, []]));
  for (let i = 1; i < lines.length; i++) {
    const cells = lines[i].split(",");
    for (let j = 0; j < names.length; j++) cols[names[j]].push(Number(cells[j]));
  }
  return cols;
}

const DASHES: (number[] | undefined)[] = [undefined, [8, 4], [2, 3], [12, 3, 2, 3]];
const MAX_CONTROLLERS = 10;

/** One controller of the experiment builder: its name from the rig's catalog, its parameter form, its
 * optional label, and the refusals that name it. */
class ControllerSlot {
  readonly element: HTMLElement;
  readonly select: HTMLSelectElement;
  readonly label: HTMLInputElement;
  readonly remove: HTMLButtonElement;
  readonly errors: HTMLElement;
  private title: HTMLElement;
  private formBox: HTMLElement;
  form: SchemaForm | null = null;
  private prefix = "exp-param";

  constructor(private ctx: Context, name: string, onRemove: () => void) {
    this.select = h("select", {}, ...(ctx.status?.controllers ?? []).map((n) => h("option", { value: n }, n)));
    this.select.value = name;
    this.label = h("input", { type: "text", autocomplete: "off", maxlength: "64" });
    this.remove = h("button", { type: "button", class: "small" }, "Remove");
    this.remove.addEventListener("click", onRemove);
    this.errors = h("div", { class: "field-error", role: "alert" });
    this.title = h("legend", {});
    this.formBox = h("div", { class: "form-box" });
    this.select.addEventListener("change", () => this.buildForm(null));
    this.element = h(
      "fieldset",
      { class: "controller-entry" },
      this.title,
      h("div", { class: "field-row" }, labelled("Controller", this.select), labelled("Label in the table", this.label), this.remove),
      h("details", {}, h("summary", {}, "Controller parameters"), this.formBox),
      this.errors,
    );
  }

  /** Ids and title for position ``i`` (the first keeps the one-controller ids); the form keeps its values. */
  place(i: number, only: boolean): void {
    const n = i === 0 ? "" : `-${i + 1}`;
    this.element.dataset.entry = String(i);
    this.select.id = `experiment-controller${n}`;
    this.label.id = `experiment-label${n}`;
    this.errors.id = `experiment-controller-errors${n}`;
    this.remove.id = `experiment-remove${n}`;
    for (const l of this.element.querySelectorAll(":scope > .field-row label")) (l as HTMLLabelElement).htmlFor = l.nextElementSibling?.id ?? "";
    this.remove.disabled = only;
    this.title.textContent = `Controller ${i + 1}`;
    this.label.placeholder = this.select.value;
    this.prefix = `exp-param${n}`;
    this.buildForm(this.form?.result().value ?? null);
  }

  /** The parameter form for the chosen controller: ``values``, else the rig's when it runs it, else its defaults. */
  buildForm(values: Record<string, unknown> | null): void {
    const info = this.ctx.controllerInfo(this.select.value);
    this.label.placeholder = this.select.value;
    this.formBox.replaceChildren();
    this.form = null;
    if (!info) return;
    const s = this.ctx.status;
    const v = values ?? (s && s.controller.name === this.select.value ? s.controller.params : info.defaults);
    this.form = new SchemaForm(info.schema, v, { idPrefix: this.prefix });
    this.formBox.append(this.form.element);
  }

  entry(): ControllerEntry {
    return { name: this.select.value, params: this.form?.result().value ?? {}, label: this.label.value };
  }

  /** Show the refusals naming this controller (keys: ``params.k``, ``name``, ``label``, "" for the whole). */
  showErrors(fields: Record<string, string>): void {
    this.errors.textContent = Object.entries(fields).map(([k, v]) => (k ? `${k}: ${humanise(v)}` : humanise(v))).join("; ");
    this.form?.setServerErrors(Object.fromEntries(Object.entries(fields).filter(([k]) => k.startsWith("params."))));
  }
}

export class ExperimentPanel {
  readonly element: HTMLElement;
  private fieldset: HTMLFieldSetElement;
  private slots: ControllerSlot[] = [];
  private slotBox: HTMLElement;
  private add: HTMLButtonElement;
  private setpoints: HTMLInputElement;
  private repeats: HTMLInputElement;
  private settle: HTMLInputElement;
  private initial: HTMLInputElement;
  private errors: HTMLElement;
  private progress: HTMLProgressElement;
  private progressText: HTMLElement;
  private cancel: HTMLButtonElement;
  private history: HTMLSelectElement;
  private results: HTMLElement;
  private overlayBox: HTMLElement;
  private overlay: Chart | null = null;
  private out: HTMLElement;
  private unitSpans: HTMLElement[] = [];
  private current: number | null = null;
  private polling = 0;
  private overlaid = new Map<number, { label: string; t: number[]; y: number[]; controller: string }>();
  private builtFor = "";
  readonly replay: ReplayView;
  readonly spectrum: SpectrumView;
  private analysed: HTMLElement;

  constructor(private ctx: Context) {
    this.replay = new ReplayView(ctx, "run");
    this.spectrum = new SpectrumView(ctx, "run", { channel: "error", part: "before" });
    this.analysed = h("p", { class: "muted", id: "run-analysed" }, "Press “analyse” on a completed run to replay it on a model or see its spectrum.");
    this.slotBox = h("div", { class: "controller-entries" });
    this.add = h("button", { type: "button", id: "experiment-add-controller" }, "Add controller");
    // a controller not in the experiment yet, else the last one again (to be labelled apart)
    this.add.addEventListener("click", () => {
      const used = this.slots.map((x) => x.select.value);
      this.addSlot(this.ctx.status?.controllers.find((n) => !used.includes(n)) ?? used.at(-1) ?? "");
    });
    const unit = () => {
      const e = h("span", { class: "field-unit" });
      this.unitSpans.push(e);
      return e;
    };
    this.setpoints = h("input", { id: "experiment-setpoints", type: "text", class: "list", autocomplete: "off" });
    this.repeats = h("input", { id: "experiment-repeats", type: "text", inputmode: "numeric", class: "num short", value: "3" });
    this.settle = h("input", { id: "experiment-settle", type: "text", inputmode: "decimal", class: "num short", value: "0.3" });
    this.initial = h("input", { id: "experiment-initial", type: "text", inputmode: "decimal", class: "num short", placeholder: "current set point" });
    this.errors = h("div", { class: "field-error", role: "alert", id: "experiment-errors" });
    const run = h("button", { type: "submit", id: "experiment-run", class: "primary" }, "Run experiment");
    this.cancel = h("button", { type: "button", id: "experiment-cancel", disabled: true }, "Cancel");
    this.cancel.addEventListener("click", () => void this.doCancel());
    this.progress = h("progress", { id: "experiment-progress", max: "1", value: "0", "aria-label": "Experiment progress" });
    this.progressText = h("div", { class: "muted", id: "experiment-progress-text", "aria-live": "polite" });
    this.history = h("select", { id: "experiment-history" });
    this.history.addEventListener("change", () => this.history.value && void this.showExperiment(Number(this.history.value)));
    this.results = h("div", { class: "results" });
    this.overlayBox = h("div", { class: "overlay-chart" });
    this.out = h("div", { class: "status-line", role: "status", id: "experiment-status" });
    const form = h(
      "form",
      { class: "experiment-form", "aria-label": "New experiment" },
      this.slotBox,
      h("div", { class: "button-row" }, this.add, h("span", { class: "field-hint" }, "several controllers run in turn, each for every set point and repeat")),
      h("div", { class: "field" }, h("label", { for: "experiment-setpoints" }, "Set points ", unit()), this.setpoints, h("div", { class: "field-hint" }, "comma-separated, within the travel")),
      h("div", { class: "field-row" }, labelled("Repeats", this.repeats), labelled("Settle time [s]", this.settle), h("div", { class: "control" }, h("label", { for: "experiment-initial" }, "Start at ", unit()), this.initial)),
      this.errors,
      h("div", { class: "button-row" }, run, this.cancel),
    );
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      void this.start();
    });
    this.fieldset = h("fieldset", { class: "operator-only", "aria-describedby": "role-banner" }, h("legend", {}, "New experiment"), form);
    this.element = h(
      "section",
      { class: "panel", "aria-labelledby": "experiment-title" },
      h("h2", { id: "experiment-title" }, "Experiments"),
      this.fieldset,
      h("div", { class: "progress-row" }, this.progress, this.progressText),
      this.out,
      h("div", { class: "field-row" }, labelled("Results of", this.history)),
      this.results,
      h("h3", {}, "Overlay of selected runs"),
      this.overlayBox,
      h("h3", {}, "Replay and spectrum of a run"),
      this.analysed,
      this.replay.element,
      this.spectrum.element,
    );
    ctx.on("role", () => (this.fieldset.disabled = !ctx.isOperator));
    this.fieldset.disabled = !ctx.isOperator;
    ctx.on("rig", (s) => {
      if (this.builtFor === s.id) return;
      this.builtFor = s.id;
      clearTimeout(this.polling);
      this.current = null;
      setHold(ctx, null);
      this.slots = [];
      this.addSlot(s.controller.name);
      const f = lengthFactor(ctx.unit);
      for (const e of this.unitSpans) e.textContent = `[${lengthLabel(ctx.unit)}]`;
      const [lo, hi] = s.travel;
      this.setpoints.value = [s.setpoint + (hi - s.setpoint) * 0.3, s.setpoint + (hi - s.setpoint) * 0.6].map((v) => fmt(v * f, 2)).join(", ");
      this.overlaid.clear();
      this.drawOverlay();
      this.analyse(null);
      void lo;
      void this.loadHistory();
    });
  }

  private addSlot(name: string): void {
    if (this.slots.length >= MAX_CONTROLLERS) return;
    const slot: ControllerSlot = new ControllerSlot(this.ctx, name, () => {
      this.slots = this.slots.filter((x) => x !== slot);
      this.placeSlots();
    });
    slot.buildForm(null);
    this.slots.push(slot);
    this.placeSlots();
  }

  private placeSlots(): void {
    this.slots.forEach((x, i) => x.place(i, this.slots.length === 1));
    this.slotBox.replaceChildren(...this.slots.map((x) => x.element));
    this.add.disabled = this.slots.length >= MAX_CONTROLLERS;
  }

  private async loadHistory(select?: number): Promise<void> {
    const rig = this.ctx.rigId;
    if (!rig) return;
    const list = (await this.ctx.api.call("get", "/api/experiments", { query: { rig, limit: 50 } })) as Experiment[];
    this.history.replaceChildren(
      h("option", { value: "" }, list.length ? "(choose an experiment)" : "(no experiments yet)"),
      ...list.map((e) => h("option", { value: String(e.id) }, `#${e.id} ${specLabels(e.spec).join(", ")} — ${e.status} — ${new Date(e.created).toLocaleString()}`)),
    );
    const running = list.find((e) => e.status === "running");
    if (select !== undefined) this.history.value = String(select);
    else if (running) this.history.value = String(running.id);
    if (running && this.current === null) this.follow(running.id);
    else if (select !== undefined) await this.showExperiment(select);
  }

  private parseSpec(): components["schemas"]["ExperimentSpec"] | null {
    const errs: string[] = [];
    const f = lengthFactor(this.ctx.unit);
    const sp = this.setpoints.value.split(/[,\s]+/).filter(Boolean).map((t) => parseNumber(t));
    if (!sp.length || sp.some((v) => v === null)) errs.push("set points: give numbers separated by commas");
    const s = this.ctx.status;
    const outside = s && sp.every((v) => v !== null) ? sp.map((v) => (v as number) / f).find((v) => v < s.travel[0] || v > s.travel[1]) : undefined;
    if (s && outside !== undefined) errs.push(`set points: ${fmtLength(outside)} is outside the travel [${fmtLength(s.travel[0])}, ${fmtLength(s.travel[1])}]`);
    const repeats = parseNumber(this.repeats.value);
    if (repeats === null || !Number.isInteger(repeats) || repeats < 1 || repeats > 100) errs.push("repeats: a whole number from 1 to 100");
    const settle = parseNumber(this.settle.value);
    if (settle === null || settle <= 0 || settle > 60) errs.push("settle time: between 0 and 60 s");
    const initial = this.initial.value.trim() ? parseNumber(this.initial.value) : null;
    if (this.initial.value.trim() && initial === null) errs.push("start: not a number");
    const entries = this.slots.map((x) => x.entry());
    const dup = duplicateLabels(entries);
    this.slots.forEach((x, i) => {
      const r = x.form?.result();
      const bad = [...(r && !r.valid ? Object.entries(r.errors).map(([k, v]) => `${k} ${v}`) : []), ...(dup.has(i) ? [dup.get(i)!] : [])];
      x.errors.textContent = bad.join("; ");
      if (bad.length) errs.push(`controller ${i + 1}: see its entry`);
    });
    this.errors.textContent = errs.join("; ");
    if (errs.length) return null;
    return {
      ...controllersPart(entries),
      setpoints: sp.map((v) => (v as number) / f),
      repeats: repeats!,
      settle_time: settle!,
      initial_position: initial === null ? null : initial / f,
      settling_band: 0.02,
    };
  }

  private async start(): Promise<void> {
    const rig = this.ctx.rigId;
    const spec = this.parseSpec();
    if (!rig || !spec) return;
    const r = await act(this.out, "Start experiment", async () => {
      try {
        return await this.ctx.api.call("post", "/api/rigs/{rig_id}/experiments", { path: { rig_id: rig }, body: spec });
      } catch (e) {
        if (e instanceof ApiError && Object.keys(e.fields).length) this.showRefusal(e.fields);
        throw e;
      }
    });
    if (!r) return;
    const id = (r as { id: number }).id;
    this.out.dataset.kind = "info";
    this.out.textContent = `Experiment #${id} started: it runs until its outcome shows here.`;
    await this.loadHistory(id);
    this.follow(id);
  }

  /** A refusal's fields: each controller's next to its entry, the others under the form. */
  private showRefusal(fields: Record<string, string>): void {
    const { entries, other } = splitErrors(fields);
    this.slots.forEach((x, i) => x.showErrors(entries.get(i) ?? {}));
    const rest = Object.entries(other).map(([k, v]) => (k ? `${k}: ${v}` : v));
    if (entries.size) rest.push(`see controller ${[...entries.keys()].map((i) => i + 1).join(", ")}`);
    this.errors.textContent = humanise(rest.join("; "));
  }

  private follow(id: number): void {
    this.current = id;
    this.cancel.disabled = false;
    if (this.ctx.rigId) setHold(this.ctx, { job: "experiment", id });
    clearTimeout(this.polling);
    const poll = async () => {
      let d: Detail | null = null;
      try {
        d = (await this.ctx.api.call("get", "/api/experiments/{experiment_id}", { path: { experiment_id: id } })) as Detail;
      } catch {
        /* retry below */
      }
      if (d) {
        this.showProgress(d);
        this.renderResults(d);
        if (d.status !== "running") {
          this.current = null;
          this.cancel.disabled = true;
          setHold(this.ctx, null);
          this.showOutcome(d);
          void this.loadHistory(id);
          void this.ctx.refreshStatus();
          return;
        }
      }
      this.polling = window.setTimeout(poll, 500);
    };
    void poll();
  }

  /** The outcome where the experiment was started: completed, or failed/cancelled with its reason. */
  private showOutcome(d: Detail): void {
    const runs = `${d.progress.completed_runs}/${d.progress.total_runs} runs`;
    this.out.dataset.kind = d.status === "completed" ? "ok" : "error";
    this.out.textContent =
      d.status === "completed"
        ? `Experiment #${d.id} completed: ${runs}.`
        : `Experiment #${d.id} ${d.status} after ${runs}${d.message ? `: ${humanise(d.message)}` : ""}.`;
    this.out.dataset.experiment = String(d.id);
  }

  private showProgress(d: Detail | Experiment): void {
    const p = d.progress;
    this.progress.value = p.fraction;
    const c = p.current;
    const phase = runPhase(c, p.total_runs, this.ctx.unit);
    this.progress.dataset.controller = c?.controller ?? "";
    this.progressText.textContent = `Experiment #${d.id}: ${d.status} — ${p.completed_runs}/${p.total_runs} runs${phase ? ` — ${phase}` : ""}${d.message ? ` — ${humanise(d.message)}` : ""}`;
    this.progress.dataset.status = d.status;
  }

  private async showExperiment(id: number): Promise<void> {
    const d = (await this.ctx.api.call("get", "/api/experiments/{experiment_id}", { path: { experiment_id: id } })) as Detail;
    this.showProgress(d);
    this.renderResults(d);
  }

  private renderResults(d: Detail): void {
    const unit = this.ctx.unit;
    const f = lengthFactor(unit);
    const fine = finerUnit(unit);
    const ff = lengthFactor(fine);
    const pm = (m: number | null | undefined, s: number | null | undefined, k = 1) => (m === null || m === undefined ? "–" : `${fmt(m * k, 3)} ± ${fmt((s ?? 0) * k, 2)}`);
    const table = h(
      "table",
      { class: "data", id: "experiment-table" },
      h("caption", {}, `Experiment #${d.id}: means ± population standard deviations (7.4), as in Tables 7.2-7.7`),
      h(
        "thead",
        {},
        h("tr", {}, ...["controller", "set point [" + lengthLabel(unit) + "]", "n", "overshoot [%]", "settling time [ms]", `steady-state error [${lengthLabel(fine)}]`, `RMSE [${lengthLabel(fine)}]`].map((t) => h("th", { scope: "col" }, t))),
      ),
      // one row group per controller, in the order they ran
      ...groupRows(d.table).map((g) =>
        h(
          "tbody",
          { "data-controller": g.controller },
          ...g.rows.map((r, i) =>
          h(
            "tr",
            {},
            i === 0 ? h("th", { scope: "rowgroup", rowspan: String(g.rows.length) }, g.controller) : null,
            h("td", {}, fmt(r.setpoint * f)),
            h("td", {}, String(r.n)),
            h("td", {}, pm(r.overshoot_mean, r.overshoot_std)),
            h("td", {}, pm(r.settling_time_mean, r.settling_time_std, 1e3)),
            h("td", {}, pm(r.steady_state_error_mean, r.steady_state_error_std, ff)),
            h("td", {}, pm(r.rmse_mean, r.rmse_std, ff)),
          ),
          ),
        ),
      ),
    );
    const exports = h(
      "p",
      { class: "exports" },
      h("a", { href: `/api/experiments/${d.id}/table.csv`, download: `experiment-${d.id}-table.csv`, id: "export-table-csv" }, "Table as CSV"),
      " ",
      h("a", { href: `/api/experiments/${d.id}/data.zip`, download: `experiment-${d.id}.zip`, id: "export-zip" }, "Download all (.zip)"),
    );
    const runs = h(
      "table",
      { class: "data runs", id: "experiment-runs" },
      h("caption", {}, "Runs (tick to overlay; overlays are kept across experiments)"),
      h("thead", {}, h("tr", {}, ...["overlay", "#", "controller", "set point", "repeat", "status", "overshoot [%]", "settling time [ms]", "export", ""].map((t) => h("th", { scope: "col" }, t)))),
      h("tbody", {}, ...d.runs.map((r) => this.runRow(d, r, f))),
    );
    this.results.replaceChildren(table, exports, runs);
  }

  private runRow(d: Detail, r: Run, f: number): HTMLElement {
    const box = h("input", { type: "checkbox", "aria-label": `overlay run ${r.id}`, "data-run": String(r.id), checked: this.overlaid.has(r.id), disabled: r.status !== "completed" });
    box.addEventListener("change", () => void this.toggleOverlay(d, r, box.checked));
    const links = r.status === "completed"
      ? h("span", {}, h("a", { href: `/api/runs/${r.id}/data.csv`, download: `run-${r.id}.csv`, class: "export-csv" }, "CSV"), " ", h("a", { href: `/api/runs/${r.id}/data.mat`, download: `run-${r.id}.mat`, class: "export-mat" }, ".mat"))
      : "";
    const analyse = h("button", { type: "button", class: "small", "aria-label": `analyse run ${r.id}`, "data-analyse": String(r.id), disabled: r.status !== "completed" }, "analyse");
    analyse.addEventListener("click", () => this.analyse(r));
    return h(
      "tr",
      { "data-run": String(r.id) },
      h("td", {}, box),
      h("td", {}, String(r.index + 1)),
      h("td", {}, runLabel(d.spec, r.index)),
      h("td", {}, fmt(r.setpoint * f)),
      h("td", {}, String(r.repeat + 1)),
      h("td", {}, r.status),
      h("td", {}, fmt(r.metrics?.overshoot_percent, 3)),
      h("td", {}, r.metrics?.settling_time == null ? "–" : fmt(r.metrics.settling_time * 1e3, 3)),
      h("td", {}, links),
      h("td", {}, analyse),
    );
  }

  /** Replay and spectrum act on run ``r`` (null: none). */
  private analyse(r: Run | null): void {
    const record = r && { kind: "run" as const, label: `run ${r.id}`, resolve: async () => r.id };
    this.analysed.textContent = r ? `Run ${r.id}: set point ${fmt(r.setpoint * lengthFactor(this.ctx.unit))} ${lengthLabel(this.ctx.unit)}, repeat ${r.repeat + 1}.` : "Press “analyse” on a completed run to replay it on a model or see its spectrum.";
    this.replay.setRecord(record);
    this.spectrum.setRecord(record);
  }

  private async toggleOverlay(d: Detail, r: Run, on: boolean): Promise<void> {
    if (!on) {
      this.overlaid.delete(r.id);
      this.drawOverlay();
      return;
    }
    const res = await fetch(`/api/runs/${r.id}/data.csv`, { credentials: "same-origin" });
    if (!res.ok) {
      this.out.textContent = `Run ${r.id}: no samples (${res.status})`;
      return;
    }
    const cols = parseTraceCsv(await res.text());
    const controller = runLabel(d.spec, r.index) || String((r.controller as { name?: string } | null)?.name ?? "");
    this.overlaid.set(r.id, {
      label: `run ${r.id} (#${d.id} ${controller}, ${fmt(r.setpoint * lengthFactor(this.ctx.unit))} ${lengthLabel(this.ctx.unit)}, rep ${r.repeat + 1})`,
      t: cols.t.map((v) => v * 1e3),
      y: (cols.position ?? []).map((v) => v * lengthFactor(this.ctx.unit)),
      controller,
    });
    this.drawOverlay();
  }

  /** All overlaid runs on one chart, each on its own x (resampled onto the first run's times). */
  private drawOverlay(): void {
    this.overlay?.destroy();
    this.overlay = null;
    this.overlayBox.replaceChildren();
    const runs = [...this.overlaid.values()];
    if (!runs.length) {
      this.overlayBox.append(h("p", { class: "muted" }, "Tick runs in the table to compare them here."));
      return;
    }
    const controllers = [...new Set(runs.map((r) => r.controller))];
    this.overlay = new Chart(this.overlayBox, {
      xLabel: "time after the step [ms]",
      yLabel: `position [${lengthLabel(this.ctx.unit)}]`,
      // one colour per controller; runs of the same controller differ by dash pattern
      series: runs.map((r, i) => {
        const k = runs.slice(0, i).filter((o) => o.controller === r.controller).length;
        return { label: r.label, color: PALETTE[controllers.indexOf(r.controller) % PALETTE.length], dash: DASHES[k % DASHES.length] };
      }),
      height: 280,
      ariaLabel: "Overlay of selected runs",
    });
    const t = runs[0].t;
    const data: number[][] = [t];
    for (const r of runs) data.push(t.map((x) => interpolate(r.t, r.y, x)));
    this.overlay.setData(data);
  }

  private async doCancel(): Promise<void> {
    if (this.current === null) return;
    const id = this.current;
    await act(this.out, "Cancel experiment", () => this.ctx.api.call("post", "/api/experiments/{experiment_id}/cancel", { path: { experiment_id: id } }));
  }
}

function interpolate(xs: number[], ys: number[], x: number): number {
  if (!xs.length || x < xs[0] || x > xs[xs.length - 1]) return null as unknown as number;
  let lo = 0;
  let hi = xs.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] <= x) lo = mid;
    else hi = mid;
  }
  const w = xs[hi] === xs[lo] ? 0 : (x - xs[lo]) / (xs[hi] - xs[lo]);
  return ys[lo] + w * (ys[hi] - ys[lo]);
}
