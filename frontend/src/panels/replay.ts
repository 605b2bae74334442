// "Replay on model" for a capture or a run (POST /api/replays): the record's step re-run in simulation on
// the rig's nominal model or on the plant parameters an identification fitted (chosen from the rig's
// identifications that fitted some), the simulated position overlaid on the measured one with the model
// error on the right axis, and the step metrics of both side by side.
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import type { Context } from "../context";
import { h, labelled, say } from "../dom";
import { modelErrorText, modelLabel, replayRows, replayTraces } from "../records/replay-data";
import { Chart, PALETTE } from "../scope/chart";
import { humanise } from "../units";
import type { RecordRef } from "./record";
import { rigIdentifications } from "../identify/job";

type Replay = components["schemas"]["ReplayOut"];
type Identification = components["schemas"]["IdentificationOut"];

/** The identifications a replay can run on: those that fitted plant parameters in the time domain. */
export function replayModels(list: Identification[]): { id: number; names: string[] }[] {
  return list.filter((d) => d.result?.parameters).map((d) => ({ id: d.id, names: Object.keys(d.result!.parameters!.values) }));
}

export class ReplayView {
  readonly element: HTMLElement;
  private model: HTMLSelectElement;
  private button: HTMLButtonElement;
  private out: HTMLElement;
  private chartBox: HTMLElement;
  private chart: Chart | null = null;
  private table: HTMLElement;
  private record: RecordRef | null = null;
  private modelsFor = "";
  /** The replay shown. */
  shown: Replay | null = null;

  constructor(
    private ctx: Context,
    private prefix: string,
  ) {
    this.model = h("select", { id: `${prefix}-replay-model` }, h("option", { value: "" }, modelLabel(null)));
    this.button = h("button", { type: "button", id: `${prefix}-replay`, disabled: true, "aria-describedby": `${prefix}-replay-status` }, "Replay on model");
    this.button.addEventListener("click", () => void this.replay());
    this.out = h("div", { class: "status-line", role: "status", id: `${prefix}-replay-status` });
    this.chartBox = h("div", { class: "replay-chart", id: `${prefix}-replay-chart` });
    this.table = h("div", { class: "replay-table" });
    this.element = h(
      "div",
      { class: "replay" },
      h(
        "div",
        { class: "field-row" },
        labelled("Model", this.model, "nominal, or an identification that fitted plant parameters (Identify tab: plant parameters to fit)"),
        this.button,
      ),
      this.out,
      this.chartBox,
      this.table,
    );
    ctx.on("role", () => this.enable());
    ctx.on("rig", (s) => s.id !== this.modelsFor && void this.loadModels());
    ctx.on("event", (e) => e.rig === ctx.rigId && e.event === "identification_finished" && void this.loadModels());
  }

  /** Act on ``record`` (null: none); a replay of another record is removed. */
  setRecord(record: RecordRef | null): void {
    if (record?.kind === this.record?.kind && record?.label === this.record?.label) {
      this.record = record;
      return;
    }
    this.record = record;
    this.button.textContent = record ? `Replay ${record.label} on model` : "Replay on model";
    this.clear();
    this.enable();
    say(this.out, "", "info");
    if (this.modelsFor !== this.ctx.rigId) void this.loadModels();
  }

  private enable(): void {
    this.button.disabled = !this.record || !this.ctx.isOperator;
    this.button.title = this.ctx.isOperator ? "" : "Log in with the operator token to replay (a replay takes the service's CPU time)";
  }

  clear(): void {
    this.chart?.destroy();
    this.chart = null;
    this.shown = null;
    this.table.replaceChildren();
  }

  /** The rig's identifications that fitted plant parameters, as the model's choices. */
  private async loadModels(): Promise<void> {
    const list = await rigIdentifications(this.ctx);
    if (!list) return;
    this.modelsFor = this.ctx.rigId ?? "";
    const chosen = this.model.value;
    this.model.replaceChildren(
      h("option", { value: "" }, modelLabel(null)),
      ...replayModels(list).map((m) => h("option", { value: String(m.id), "data-names": m.names.join(",") }, modelLabel(m.id, m.names))),
    );
    if ([...this.model.options].some((o) => o.value === chosen)) this.model.value = chosen;
  }

  private async replay(): Promise<void> {
    const record = this.record;
    if (!record || record.kind === "identification") return;
    const identification = this.model.value ? Number(this.model.value) : null;
    const names = this.model.selectedOptions[0]?.dataset.names?.split(",").filter(Boolean) ?? [];
    const on = modelLabel(identification, names);
    say(this.out, `Replaying ${record.label} on ${on}…`, "info");
    let r: Replay;
    try {
      const id = await record.resolve();
      if (id === null) throw new ApiError(404, `${record.label} is not stored yet: try again in a moment`);
      r = await this.ctx.api.call("post", "/api/replays", { body: { [record.kind]: id, identification } });
    } catch (e) {
      if (record !== this.record) return;
      const msg = e instanceof ApiError ? (Object.values(e.fields)[0] ?? e.message) : (e as Error).message;
      say(this.out, `No replay of ${record.label}: ${humanise(msg)}`, "error");
      return;
    }
    if (record !== this.record) return;
    this.draw(r, record.label, on);
    say(this.out, `${record.label} replayed on ${on}: ${modelErrorText(r)}.`, r.tripped ? "error" : "ok");
  }

  private draw(r: Replay, label: string, on: string): void {
    const tr = replayTraces(r, this.ctx.unit);
    this.chart?.destroy();
    this.chart = new Chart(this.chartBox, {
      title: `${label}: measured and replayed on ${on}`,
      xLabel: "time after the step [ms]",
      yLabel: `position [${tr.unit}]`,
      y2Label: `model error [${tr.errorUnit}]`,
      series: [
        { label: `measured [${tr.unit}]`, color: PALETTE[0], width: 2 },
        { label: `simulated [${tr.unit}]`, color: PALETTE[1], width: 1.5, dash: [8, 4] },
        { label: `model error, measured − simulated [${tr.errorUnit}]`, color: PALETTE[3], scale: "y2" },
      ],
      height: 300,
      ariaLabel: `${label}: measured and simulated position against time, with the model error`,
    });
    this.chart.setData([tr.t, tr.measured, tr.simulated, tr.error]);
    const rows = replayRows(r).map((row) => h("tr", { "data-metric": row.key }, h("th", { scope: "row" }, row.label), h("td", { "data-col": "measured" }, row.measured), h("td", { "data-col": "simulated" }, row.simulated)));
    this.table.replaceChildren(
      h(
        "table",
        { class: "data", id: `${this.prefix}-replay-table` },
        h("caption", {}, `Step metrics of ${label}, measured and replayed on ${on}`),
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "quantity"), h("th", { scope: "col" }, "measured"), h("th", { scope: "col" }, "simulated"))),
        h("tbody", {}, ...rows),
        h("tfoot", {}, h("tr", { "data-metric": "model_error" }, h("th", { scope: "row" }, "model error"), h("td", { colspan: 2 }, modelErrorText(r).replace(/^model error \(measured − simulated\): /, "")))),
      ),
    );
    this.shown = r;
  }

  /** The uPlot drawn, for the page's tests. */
  get plot() {
    return this.chart?.plot ?? null;
  }
}
