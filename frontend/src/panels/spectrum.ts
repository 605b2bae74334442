// The PSD view of one record (GET /api/{captures|runs|identifications}/{id}/psd): a channel and a segment
// (e.g. the error at rest, before the trigger) chosen, the Welch density drawn on a log-log chart with its
// unit, and its rms, resolution and samples in a line.
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import type { Context } from "../context";
import { h, labelled, say } from "../dom";
import { PARTS, psdView, type Part } from "../records/psd-data";
import { Chart, PALETTE } from "../scope/chart";
import { humanise } from "../units";
import type { RecordRef } from "./record";

type Spectrum = components["schemas"]["Spectrum"];

/** A refusal in the chooser's words: ``segment: 3 samples before: ...`` for the service's ``query.part``. */
export function refusal(e: ApiError): string {
  const [key, msg] = Object.entries(e.fields)[0] ?? ["", e.message];
  const name = { "query.part": "segment", "query.channel": "channel" }[key] ?? key;
  return name ? `${name}: ${msg}` : msg;
}

export class SpectrumView {
  readonly element: HTMLElement;
  private channel: HTMLSelectElement;
  private part: HTMLSelectElement;
  private button: HTMLButtonElement;
  private out: HTMLElement;
  private chartBox: HTMLElement;
  private chart: Chart | null = null;
  private summary: HTMLElement;
  private record: RecordRef | null = null;
  /** A spectrum of the record was asked for: the chooser's changes ask again. */
  private asked = false;
  /** The spectrum drawn. */
  shown: Spectrum | null = null;

  constructor(
    private ctx: Context,
    /** Prefix of the element ids (``capture``: ``capture-psd-channel``). */
    prefix: string,
    private defaults: { channel: string; part: Part },
  ) {
    this.channel = h("select", { id: `${prefix}-psd-channel` }, h("option", { value: defaults.channel }, defaults.channel));
    this.part = h("select", { id: `${prefix}-psd-part` }, ...PARTS.map((p) => h("option", { value: p.value }, p.label)));
    this.part.value = defaults.part;
    this.button = h("button", { type: "button", id: `${prefix}-psd`, disabled: true }, "Power spectral density");
    this.button.addEventListener("click", () => void this.load());
    for (const e of [this.channel, this.part]) e.addEventListener("change", () => this.asked && void this.load());
    this.out = h("div", { class: "status-line", role: "status", id: `${prefix}-psd-status` });
    this.chartBox = h("div", { class: "psd-chart", id: `${prefix}-psd-chart` });
    this.summary = h("p", { class: "muted", id: `${prefix}-psd-summary` });
    this.element = h(
      "div",
      { class: "spectrum" },
      h("div", { class: "field-row" }, labelled("Channel", this.channel), labelled("Segment", this.part), this.button),
      this.out,
      this.chartBox,
      this.summary,
    );
  }

  /** Act on ``record`` (null: none); what was drawn of another record is removed. */
  setRecord(record: RecordRef | null): void {
    if (record?.kind === this.record?.kind && record?.label === this.record?.label) {
      this.record = record;
      return;
    }
    this.record = record;
    this.button.disabled = record === null;
    this.button.textContent = record ? `Power spectral density of ${record.label}` : "Power spectral density";
    this.clear();
    say(this.out, "", "info");
  }

  /** Remove the chart. */
  clear(): void {
    this.asked = false;
    this.chart?.destroy();
    this.chart = null;
    this.shown = null;
    this.summary.textContent = "";
  }

  /** Fetch and draw the spectrum of the chosen channel and segment. */
  async load(): Promise<void> {
    const record = this.record;
    if (!record) return;
    const query = { channel: this.channel.value || this.defaults.channel, part: this.part.value as Part };
    say(this.out, `Estimating the spectrum of ${record.label}…`, "info");
    this.asked = true;
    let s: Spectrum;
    try {
      const id = await record.resolve();
      if (id === null) throw new ApiError(404, `${record.label} is not stored yet: try again in a moment`);
      const path = { record_id: id };
      s =
        record.kind === "capture"
          ? await this.ctx.api.call("get", "/api/captures/{record_id}/psd", { path, query })
          : record.kind === "run"
            ? await this.ctx.api.call("get", "/api/runs/{record_id}/psd", { path, query })
            : await this.ctx.api.call("get", "/api/identifications/{record_id}/psd", { path, query });
    } catch (e) {
      if (record !== this.record) return;
      this.chart?.destroy();
      this.chart = null;
      this.shown = null;
      this.summary.textContent = "";
      const msg = e instanceof ApiError ? refusal(e) : (e as Error).message;
      say(this.out, `No spectrum of ${record.label}: ${humanise(msg)}`, "error");
      return;
    }
    if (record !== this.record) return;
    this.fillChannels(s.channels, s.channel);
    this.draw(s);
    say(this.out, "", "info");
  }

  private fillChannels(channels: string[], chosen: string): void {
    const now = [...this.channel.options].map((o) => o.value);
    if (JSON.stringify(now) !== JSON.stringify(channels)) this.channel.replaceChildren(...channels.map((c) => h("option", { value: c }, c)));
    this.channel.value = chosen;
  }

  private draw(s: Spectrum): void {
    const view = psdView(s, this.ctx.unit);
    // whole decades of frequency, so that the log axis is labelled at 1, 2 and 5 of each
    const decades: [number, number] | null = view.frequency.length ? [10 ** Math.floor(Math.log10(view.frequency[0])), 10 ** Math.ceil(Math.log10(view.frequency[view.frequency.length - 1]))] : null;
    this.chart?.destroy();
    this.chart = new Chart(this.chartBox, {
      title: `Power spectral density of ${this.record?.label ?? ""}: ${s.channel}`,
      xLabel: "frequency [Hz]",
      yLabel: `PSD [${view.unit}]`,
      xLog: true,
      yLog: true,
      xRange: () => decades,
      zoom: false,
      series: [{ label: `${s.channel} [${view.unit}]`, color: PALETTE[5] }],
      height: 260,
      ariaLabel: `Power spectral density of ${s.channel} in ${view.unit} against frequency in Hz, log-log`,
    });
    this.chart.setData([view.frequency, view.density] as ArrayLike<number>[]);
    this.shown = s;
    this.summary.textContent = view.summary;
  }

  /** The uPlot drawn, for the page's tests. */
  get plot() {
    return this.chart?.plot ?? null;
  }
}
