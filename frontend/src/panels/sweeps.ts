// Sweeps: a spec editor (started from a preset, edited as JSON, the service's 422 naming the field), Start
// and Cancel with polled progress, the past sweeps; the results as a heatmap of a metric over two varied
// fields, a histogram and a scatter for random designs, and the paged table with its exports.
import type { components } from "../api/schema";
import { ApiError } from "../api/client";
import type { Context } from "../context";
import { h, labelled, say } from "../dom";
import { Chart } from "../scope/chart";
import { PRESETS, parseSpecText, presetText } from "../sweeps/presets";
import { heatmapSvg, histogramSvg } from "../sweeps/svg";
import { axesOf, binCount, cellText, gridAxes, heading, heatmapCells, histogram, type Row } from "../sweeps/table";
import { humanise } from "../units";

type Sweep = components["schemas"]["SweepOut"];

const PAGE = 50;
/** Rows the tab holds for its pictures and table (about 1 kB each in the browser). */
const MAX_ROWS = 200_000;
const EXPORTS: [string, string][] = [
  ["csv", "CSV"],
  ["jsonl", "JSON lines"],
  ["parquet", "Parquet"],
];

/** The sweep's metric columns (the spec's, defaults filled in by the service). */
function metricsOf(s: Sweep): string[] {
  return s.spec.metrics ?? [];
}

export class SweepPanel {
  readonly element: HTMLElement;
  private preset = h("select", { id: "sweep-preset" });
  private editor = h("textarea", { id: "sweep-spec", rows: "16", spellcheck: "false", class: "code" });
  private status = h("div", { class: "status-line", role: "status", id: "sweep-status" });
  private startButton = h("button", { type: "submit", id: "sweep-start", class: "primary" }, "Start sweep");
  private cancelButton = h("button", { type: "button", id: "sweep-cancel", disabled: true }, "Cancel");
  private progress = h("progress", { id: "sweep-progress", max: "1", value: "0", "aria-label": "Sweep progress" });
  private progressText = h("div", { class: "muted", id: "sweep-progress-text", "aria-live": "polite" });
  private history = h("select", { id: "sweep-history" });
  private metric = h("select", { id: "sweep-metric" });
  private xAxis = h("select", { id: "sweep-x" });
  private yAxis = h("select", { id: "sweep-y" });
  private heatmap = h("div", { id: "sweep-heatmap", class: "sweep-figure" });
  private distribution = h("div", { id: "sweep-histogram", class: "sweep-figure" });
  private scatterBox = h("div", { id: "sweep-scatter" });
  private scatterField = h("select", { id: "sweep-scatter-x" });
  private scatter: Chart | null = null;
  private table = h("div", { id: "sweep-table" });
  private exports = h("p", { id: "sweep-export", class: "button-row" });
  private results = h("div", { id: "sweep-results", hidden: true });
  private sweep: Sweep | null = null;
  private rows: Row[] = [];
  private page = 0;
  private polling = 0;
  /** The sweep being opened: a late answer for another is dropped. */
  private opening = 0;

  constructor(private ctx: Context) {
    this.preset.append(...PRESETS.map((p) => h("option", { value: p.id }, p.title)));
    this.preset.addEventListener("change", () => this.loadPreset());
    this.loadPreset();
    this.cancelButton.addEventListener("click", () => void this.cancel());
    this.history.addEventListener("change", () => void this.open(Number(this.history.value)));
    for (const s of [this.metric, this.xAxis, this.yAxis, this.scatterField]) s.addEventListener("change", () => this.draw());
    const form = h(
      "form",
      {},
      labelled("Start from", this.preset),
      labelled("Spec (JSON, docs/sweeps.md: base, grid, random, metrics, executor, workers)", this.editor),
      this.status,
      h("div", { class: "button-row" }, this.startButton, this.cancelButton),
    );
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      void this.start();
    });
    this.results.append(
      h("div", { class: "field-row" }, labelled("Metric", this.metric), labelled("x", this.xAxis), labelled("y", this.yAxis)),
      h("h3", {}, "Heatmap"),
      this.heatmap,
      h("h3", {}, "Distribution"),
      this.distribution,
      h("div", { class: "field-row" }, labelled("Scatter against", this.scatterField)),
      this.scatterBox,
      h("h3", {}, "Table"),
      this.exports,
      this.table,
    );
    this.element = h(
      "section",
      { class: "panel", "aria-labelledby": "sweep-title" },
      h("h2", { id: "sweep-title" }, "Sweeps"),
      h("p", { class: "muted" }, "Runs one scenario many times in the simulator with fields varied (a grid, a Monte Carlo): no rig moves. One sweep at a time."),
      h("fieldset", {}, h("legend", {}, "New sweep"), form),
      h("div", { class: "progress-row" }, this.progress, this.progressText),
      h("div", { class: "field-row" }, labelled("Results of", this.history)),
      this.results,
    );
    this.element.addEventListener("tab-shown", () => void this.refreshList());
  }

  private loadPreset(): void {
    const p = PRESETS.find((q) => q.id === this.preset.value) ?? PRESETS[0];
    this.editor.value = presetText(p);
  }

  private async start(): Promise<void> {
    let spec: Record<string, unknown>;
    try {
      spec = parseSpecText(this.editor.value);
    } catch (e) {
      say(this.status, (e as Error).message, "error");
      return;
    }
    say(this.status, "Starting…");
    try {
      const out = await this.ctx.api.request("post", "/api/sweeps", spec);
      const id = (out as components["schemas"]["JobCreated"]).id;
      say(this.status, `Sweep #${id} started`, "ok");
      await this.refreshList(id);
      await this.open(id);
    } catch (e) {
      const fields = e instanceof ApiError ? Object.entries(e.fields) : [];
      const text = fields.length ? fields.map(([k, v]) => `${k}: ${v}`).join("; ") : (e as Error).message;
      say(this.status, `Refused: ${humanise(text)}`, "error");
    }
  }

  private async cancel(): Promise<void> {
    if (!this.sweep) return;
    try {
      await this.ctx.api.call("post", "/api/sweeps/{sweep_id}/cancel", { path: { sweep_id: this.sweep.id } });
    } catch (e) {
      say(this.status, `Cancel refused: ${(e as Error).message}`, "error");
    }
  }

  private async refreshList(select?: number): Promise<void> {
    const list = await this.ctx.api.call("get", "/api/sweeps", { query: { limit: 50 } });
    const chosen = select ?? (this.history.value ? Number(this.history.value) : undefined);
    this.history.replaceChildren(
      h("option", { value: "" }, "—"),
      ...list.map((s) => h("option", { value: String(s.id) }, `#${s.id} ${s.spec.base.plant ? String((s.spec.base.plant as { model?: string }).model ?? "") : ""} ${s.progress.total} scenarios, ${s.status}`)),
    );
    if (chosen !== undefined) this.history.value = String(chosen);
  }

  /** Show sweep ``id``: its progress (polled while it runs) and its rows so far. */
  private async open(id: number): Promise<void> {
    clearTimeout(this.polling);
    if (!Number.isFinite(id) || id <= 0) return;
    if (this.sweep?.id !== id) {
      this.rows = [];
      this.page = 0;
    }
    this.opening = id;
    const sweep = await this.ctx.api.call("get", "/api/sweeps/{sweep_id}", { path: { sweep_id: id } });
    while (this.opening === id && this.rows.length < Math.min(sweep.progress.stored, MAX_ROWS)) {
      const more = await this.ctx.api.call("get", "/api/sweeps/{sweep_id}/rows", { path: { sweep_id: id }, query: { offset: this.rows.length, limit: 100_000 } });
      if (this.opening !== id || !more.length) break;
      this.rows.push(...(more as Row[]));
    }
    if (this.opening !== id) return; // another sweep was chosen meanwhile
    const first = this.sweep?.id !== id;
    this.sweep = sweep;
    const p = sweep.progress;
    this.progress.value = p.fraction;
    this.progress.dataset.status = sweep.status;
    const capped = p.stored > MAX_ROWS ? ` (the first ${MAX_ROWS.toLocaleString()} rows shown: the whole table is in the exports)` : "";
    this.progressText.textContent = `Sweep #${id}: ${sweep.status} — ${p.done}/${p.total} scenarios${capped}${sweep.message ? ` — ${humanise(sweep.message)}` : ""}`;
    const running = sweep.status === "running";
    this.cancelButton.disabled = !running;
    if (first) this.choices();
    this.draw();
    if (running) this.polling = window.setTimeout(() => void this.open(id), 1000);
    else void this.refreshList(id);
  }

  /** The selects for a newly opened sweep: its metrics, its grid axes (all varied fields) and the scatter's field. */
  private choices(): void {
    const s = this.sweep!;
    const paths = s.columns.filter((c) => c in s.units && !metricsOf(s).includes(c));
    const option = (c: string) => h("option", { value: c }, heading(c, s.units));
    this.metric.replaceChildren(...metricsOf(s).map(option));
    this.xAxis.replaceChildren(...paths.map(option));
    this.yAxis.replaceChildren(...paths.map(option));
    this.scatterField.replaceChildren(...paths.map(option));
    const grid = Object.keys(s.spec.grid ?? {});
    this.xAxis.value = grid[0] ?? paths[0] ?? "";
    this.yAxis.value = grid[1] ?? paths[1] ?? paths[0] ?? "";
    this.scatterField.value = Object.keys(s.spec.random?.vary ?? {})[0] ?? paths[0] ?? "";
    this.exports.replaceChildren(
      "Export: ",
      ...EXPORTS.map(([kind, text]) => h("a", { href: s.links[kind], download: "", class: "button", "data-kind": kind }, text)),
    );
  }

  private draw(): void {
    const s = this.sweep;
    this.results.hidden = !s;
    if (!s) return;
    const metric = this.metric.value;
    const paths = s.columns.filter((c) => c in s.units && !metricsOf(s).includes(c));
    const axes = axesOf(this.rows, paths);
    const grid = gridAxes(this.rows, paths).map((a) => a.path);
    const x = axes.find((a) => a.path === this.xAxis.value);
    const y = axes.find((a) => a.path === this.yAxis.value);
    if (x && y && x.path !== y.path && grid.includes(x.path) && grid.includes(y.path)) {
      const cells = heatmapCells(this.rows, x, y, metric);
      const counts = { unstable: 0, error: 0 };
      for (const c of cells) if (c.state === "unstable" || c.state === "error") counts[c.state] += 1;
      this.heatmap.replaceChildren(
        heatmapSvg(cells, x, y, metric, s.units),
        h("p", { class: "muted" }, `Hatched: unstable (${counts.unstable}); crossed: error (${counts.error}); grey: undefined or not computed yet. Several rows in a cell show their mean.`),
      );
    } else {
      this.heatmap.replaceChildren(h("p", { class: "muted" }, "A heatmap needs two different grid fields (each value on several rows) for x and y."));
    }
    const values = this.rows.filter((r) => !r.error && r.stable !== false).map((r) => r[metric]).filter((v): v is number => typeof v === "number");
    this.distribution.replaceChildren(
      values.length ? histogramSvg(histogram(values, binCount(values.length)), metric, s.units[metric] ?? "") : h("p", { class: "muted" }, "No stable row with this metric yet."),
      h("p", { class: "muted" }, `${values.length} of ${this.rows.length} rows (stable, without error).`),
    );
    this.drawScatter(metric, values.length);
    this.drawTable();
  }

  private drawScatter(metric: string, n: number): void {
    const s = this.sweep!;
    const field = this.scatterField.value;
    this.scatter?.destroy();
    this.scatter = null;
    this.scatterBox.replaceChildren();
    if (!n || !field) return;
    const pairs = this.rows
      .filter((r) => !r.error && r.stable !== false && typeof r[field] === "number" && typeof r[metric] === "number")
      .map((r) => [r[field] as number, r[metric] as number])
      .sort((a, b) => a[0] - b[0]);
    // a log x axis for a log-uniform draw, a logspace axis or values that are log-spaced; both axes' ticks
    // in engineering format with the fields' units
    const xLog = Boolean(s.spec.random?.vary[field]?.log_uniform || s.spec.grid?.[field]?.logspace || axesOf(this.rows, [field])[0].log);
    this.scatter = new Chart(this.scatterBox, {
      xLabel: xLog ? `${field} (log)` : field,
      xUnit: s.units[field] ?? "",
      xLog,
      yLabel: metric,
      yUnit: s.units[metric] || "1",
      points: true,
      zoom: false,
      legend: false,
      height: 240,
      series: [{ label: metric, color: "#1f6feb" }],
      ariaLabel: `${metric} against ${field}`,
    });
    this.scatter.setData([pairs.map((p) => p[0]), pairs.map((p) => p[1])]);
  }

  private drawTable(): void {
    const s = this.sweep!;
    const pages = Math.max(1, Math.ceil(this.rows.length / PAGE));
    this.page = Math.min(this.page, pages - 1);
    const shown = this.rows.slice(this.page * PAGE, (this.page + 1) * PAGE);
    const go = (d: number) => () => {
      this.page += d;
      this.drawTable();
    };
    const prev = h("button", { type: "button", id: "sweep-prev", disabled: this.page === 0 }, "‹ previous");
    const next = h("button", { type: "button", id: "sweep-next", disabled: this.page >= pages - 1 }, "next ›");
    prev.addEventListener("click", go(-1));
    next.addEventListener("click", go(1));
    this.table.replaceChildren(
      h(
        "table",
        { class: "data" },
        h("thead", {}, h("tr", {}, h("th", {}, "#"), ...s.columns.map((c) => h("th", { scope: "col" }, heading(c, s.units))))),
        h(
          "tbody",
          {},
          ...shown.map((r, k) =>
            h(
              "tr",
              { "data-stable": String(r.stable), "data-error": r.error ? "true" : null },
              h("td", {}, String(this.page * PAGE + k)),
              ...s.columns.map((c) => h("td", {}, cellText(r[c], s.units[c]))),
            ),
          ),
        ),
      ),
      h("div", { class: "button-row" }, prev, h("span", { class: "muted", id: "sweep-page" }, `page ${this.page + 1} of ${pages} (${this.rows.length} rows)`), next),
    );
  }
}
