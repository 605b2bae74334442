// The live scope: two synchronised charts (positions + tracking error; control outputs), with window
// length, pause, drag-zoom and A/B cursors with readouts. While live, the stream worker draws the traces
// at display refresh on a canvas over each chart (x: seconds before the newest sample), and the page
// redraws a chart's axes only when a range changes; paused, the charts show the page's full-rate ring.
import { h, labelled } from "../dom";
import type { DrawnMessage, StreamConnection } from "../stream/connection";
import type { FrameHeader, HelloMessage } from "../stream/decoder";
import { finerUnit, fmt, lengthFactor, lengthLabel, type LengthUnit } from "../units";
import { Chart, PALETTE } from "./chart";
import { extract, SampleRing, type Series } from "./ring";
import type { Ranges, TraceSpec } from "./traces";

const WINDOWS = [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5];
const POSITION_CHANNELS = ["position", "command", "model_position"] as const;
const POSITION_LABELS: Record<string, string> = {
  position: "position",
  command: "command (shaped)",
  model_position: "reference model",
  error: "error",
};

export interface ScopeStats {
  framesReceived: number;
  samplesReceived: number;
  /** Frames drawn: by the worker while live, by the page while paused. */
  draws: number;
  /** Points per series in the last drawing. */
  points: number;
  dropped: number;
  gapSamples: number;
  lastFrameAt: number;
}

export class LiveScope {
  readonly element: HTMLElement;
  stats: ScopeStats = { framesReceived: 0, samplesReceived: 0, draws: 0, points: 0, dropped: 0, gapSamples: 0, lastFrameAt: 0 };
  private ring: SampleRing | null = null;
  private hello: HelloMessage | null = null;
  private unit: LengthUnit = "mm";
  private windowSeconds = 0.5;
  private paused = false;
  private pos: Chart | null = null;
  private ctl: Chart | null = null;
  private posSeries: Series | undefined;
  private ctlSeries: Series | undefined;
  private posChannels: number[] = [];
  private ctlChannels: number[] = [];
  private chartsBox: HTMLElement;
  private pauseButton: HTMLButtonElement;
  private windowSelect: HTMLSelectElement;
  private readout: HTMLElement;
  private cursorA: HTMLInputElement;
  private cursorB: HTMLInputElement;
  private info: HTMLElement;
  private nextCursor: "a" | "b" = "a";
  /** Newest sample index drawn (by the worker while live). */
  private lastEnd = 0;
  private ranges: Record<string, Ranges> = {};
  private overlays: HTMLCanvasElement[] = [];
  private workerDraws = 0;
  private pageDraws = 0;
  /** An x range chosen by dragging over a live chart, applied once paused. */
  private liveZoom: [number, number] | null = null;
  private infoAt = 0;

  constructor(private stream: StreamConnection) {
    this.pauseButton = h("button", { type: "button", class: "pause", "aria-pressed": "false" }, "Pause");
    this.pauseButton.addEventListener("click", () => this.setPaused(!this.paused));
    this.windowSelect = h("select", { id: "scope-window" });
    for (const w of WINDOWS) this.windowSelect.append(h("option", { value: String(w) }, w < 1 ? `${w * 1000} ms` : `${w} s`));
    this.windowSelect.value = String(this.windowSeconds);
    this.windowSelect.addEventListener("change", () => {
      this.windowSeconds = Number(this.windowSelect.value);
      if (this.paused) this.drawWindow();
      else this.showLive();
    });
    this.cursorA = h("input", { id: "cursor-a", type: "text", inputmode: "decimal", class: "num short", placeholder: "click chart" });
    this.cursorB = h("input", { id: "cursor-b", type: "text", inputmode: "decimal", class: "num short", placeholder: "click chart" });
    for (const [box, name] of [[this.cursorA, "a"], [this.cursorB, "b"]] as const) {
      box.addEventListener("change", () => {
        const v = box.value.trim() === "" ? null : Number(box.value);
        this.setCursor(name, v !== null && Number.isFinite(v) ? v : null);
      });
    }
    const clearCursors = h("button", { type: "button", class: "small" }, "Clear cursors");
    clearCursors.addEventListener("click", () => {
      this.setCursor("a", null);
      this.setCursor("b", null);
    });
    this.readout = h("div", { class: "readout", "aria-live": "polite" });
    this.info = h("span", { class: "muted scope-info" });
    this.chartsBox = h("div", { class: "charts" }, h("p", { class: "muted" }, "Waiting for the stream…"));
    const toolbar = h(
      "div",
      { class: "toolbar", role: "toolbar", "aria-label": "Scope" },
      this.pauseButton,
      labelled("Window", this.windowSelect),
      labelled("Cursor A [s]", this.cursorA),
      labelled("Cursor B [s]", this.cursorB),
      clearCursors,
      this.info,
    );
    this.element = h(
      "section",
      { class: "panel scope", "aria-labelledby": "scope-title" },
      h("h2", { id: "scope-title" }, "Live scope"),
      toolbar,
      this.chartsBox,
      h("p", { class: "hint" }, "Drag across a chart to zoom in (pauses); double-click to zoom out; click to place cursor A, then B."),
      this.readout,
    );
    stream.listen({ drawn: (m) => this.onDrawn(m) });
  }

  /** Whether the worker draws the traces now. */
  private get live(): boolean {
    return !this.paused && this.pos !== null;
  }

  get isPaused(): boolean {
    return this.paused;
  }

  /** A new stream (or a reconnected one): channels, units and sample rate from its hello. */
  configure(hello: HelloMessage, unit: LengthUnit): void {
    const same = this.hello && this.ring && this.hello.rig === hello.rig && this.unit === unit &&
      JSON.stringify(this.hello.channels) === JSON.stringify(hello.channels) && this.hello.sample_rate === hello.sample_rate;
    this.hello = hello;
    this.unit = unit;
    if (same) return; // a reconnect to the same rig: keep the trace, the ring notices a restart by its indices
    const rate = hello.sample_rate / Math.max(1, hello.decimation);
    this.ring = new SampleRing(Math.min(400_000, Math.ceil(rate * 10)), hello.channels.length);
    this.windowSeconds = hello.rig.startsWith("piezo") ? 0.05 : 0.5;
    this.windowSelect.value = String(this.windowSeconds);
    this.buildCharts();
  }

  private buildCharts(): void {
    const hello = this.hello!;
    this.pos?.destroy();
    this.ctl?.destroy();
    this.chartsBox.replaceChildren();
    this.ranges = {};
    this.lastEnd = 0;
    const ch = hello.channels;
    this.posChannels = [...POSITION_CHANNELS.map((n) => ch.indexOf(n)).filter((i) => i >= 0)];
    const err = ch.indexOf("error");
    const fine = finerUnit(this.unit);
    const posSpecs = this.posChannels.map((i, k) => ({
      label: `${POSITION_LABELS[ch[i]] ?? ch[i]} [${lengthLabel(this.unit)}]`,
      color: PALETTE[k],
      dash: ch[i] === "model_position" ? [6, 3] : undefined,
      width: 1, // hairlines: software rasterisers (no GPU) stroke them several times faster than 1.5 px
    }));
    if (err >= 0) {
      this.posChannels.push(err);
      posSpecs.push({ label: `error [${lengthLabel(fine)}]`, color: PALETTE[3], scale: "y2", width: 1 } as never);
    }
    this.posScales = this.posChannels.map((i) => (ch[i] === "error" ? lengthFactor(fine) : lengthFactor(this.unit)));
    const xRange = () => this.xRange();
    this.pos = new Chart(this.chartsBox, {
      xLabel: "time [s]",
      yLabel: `position [${lengthLabel(this.unit)}]`,
      y2Label: err >= 0 ? `error [${lengthLabel(fine)}]` : undefined,
      series: posSpecs,
      height: 280,
      syncKey: "live",
      xRange,
      yRange: (scale) => (this.live ? (this.ranges.pos?.[scale] ?? null) : null),
      ariaLabel: "Live position, command, reference model and error",
    });
    this.ctlChannels = ch.map((n, i) => (n.startsWith("control_") ? i : -1)).filter((i) => i >= 0);
    const units = this.ctlChannels.map((i) => hello.units[ch[i]] ?? "");
    const unitText = [...new Set(units)].join(", ");
    this.ctl = new Chart(this.chartsBox, {
      xLabel: "time [s]",
      yLabel: "control",
      ...(units.every((x) => x === units[0]) ? { yUnit: units[0] ?? "" } : { yLabel: `control [${unitText}]` }),
      series: this.ctlChannels.map((i, k) => ({ label: `${ch[i].replace("control_", "")} [${units[k]}]`, color: PALETTE[4 + (k % 4)], width: 1 })),
      height: 180,
      syncKey: "live",
      reserveRight: err >= 0,
      xRange,
      yRange: (scale) => (this.live ? (this.ranges.ctl?.[scale] ?? null) : null),
      ariaLabel: "Live control outputs",
    });
    this.overlays = [];
    for (const [id, chart, channels, scales] of [
      ["pos", this.pos, this.posChannels, this.posScales],
      ["ctl", this.ctl, this.ctlChannels, this.ctlChannels.map(() => 1)],
    ] as const) {
      chart.plot.over.addEventListener("mousedown", () => (this.dragStart = chart.plot.cursor.left ?? 0));
      chart.plot.over.addEventListener("click", () => this.onChartClick(chart));
      chart.plot.over.addEventListener("dblclick", () => {
        this.zoomed = false;
        if (this.paused) this.drawWindow();
      });
      chart.plot.hooks.setSelect = [
        ...(chart.plot.hooks.setSelect ?? []),
        (u) => {
          if (u.select.width <= 2) return;
          if (this.live) {
            // the live x axis runs from -window to 0 (seconds before the newest sample drawn)
            const w = this.windowSeconds;
            const end = this.lastEnd / this.hello!.sample_rate;
            const px = u.over.clientWidth || 1;
            this.liveZoom = [end - w + (u.select.left / px) * w, end - w + ((u.select.left + u.select.width) / px) * w];
          }
          this.zoomed = true;
          if (!this.paused) this.setPaused(true);
        },
      ];
      // the worker's canvas over the plot area (under uPlot's cursor and selection)
      const overlay = h("canvas", { class: "live-traces", "aria-hidden": "true" });
      overlay.style.cssText = "position: absolute; inset: 0; width: 100%; height: 100%; pointer-events: none";
      chart.plot.over.prepend(overlay);
      this.overlays.push(overlay);
      const spec = () => ({
        width: Math.max(1, Math.round(chart.plot.bbox.width)),
        height: Math.max(1, Math.round(chart.plot.bbox.height)),
        dpr: devicePixelRatio,
        series: channels.map((channel, k): TraceSpec => {
          const s = chart.spec.series[k];
          return { channel, factor: scales[k], scale: s.scale ?? "y", color: s.color, width: s.width ?? 1.5, dash: s.dash };
        }),
      });
      this.stream.view(id, spec(), overlay.transferControlToOffscreen());
      chart.plot.hooks.setSize = [...(chart.plot.hooks.setSize ?? []), () => this.stream.view(id, spec())];
    }
    if (this.paused) this.drawWindow();
    else this.showLive();
  }

  private posScales: number[] = [];
  private dragStart = 0;
  private zoomed = false;

  private onChartClick(chart: Chart): void {
    const left = chart.plot.cursor.left ?? -1;
    if (left < 0 || Math.abs(left - this.dragStart) > 3) return; // a drag (zoom), not a click
    const x = chart.plot.posToVal(left, "x");
    const t = this.live ? x + this.lastEnd / this.hello!.sample_rate : x;
    this.setCursor(this.nextCursor, t);
    this.nextCursor = this.nextCursor === "a" ? "b" : "a";
  }

  setCursor(name: "a" | "b", t: number | null): void {
    for (const c of [this.pos, this.ctl]) if (c) c.cursors[name] = t;
    (name === "a" ? this.cursorA : this.cursorB).value = t === null ? "" : fmt(t, 7);
    if (this.live) this.sendLive();
    else {
      this.pos?.plot.redraw(false);
      this.ctl?.plot.redraw(false);
    }
    this.updateReadout();
  }

  /** Value of ring channel ``j`` times ``scale`` at the sample nearest to ``t`` seconds, or null. */
  private valueAt(j: number, scale: number, t: number | null): number | null {
    const ring = this.ring;
    if (t === null || !ring || !ring.length || !this.hello) return null;
    const idx = t * this.hello.sample_rate;
    const i = Math.min(ring.length - 1, ring.lowerBound(idx));
    const prev = Math.max(0, i - 1);
    const p = Math.abs(ring.index[ring.at(prev)] - idx) < Math.abs(ring.index[ring.at(i)] - idx) ? ring.at(prev) : ring.at(i);
    if (Math.abs(ring.index[p] - idx) > 2 * this.hello.decimation) return null; // outside the ring
    return ring.columns[j][p] * scale;
  }

  private updateReadout(): void {
    const a = this.pos?.cursors.a ?? null;
    const b = this.pos?.cursors.b ?? null;
    if (!this.pos || !this.ctl || (a === null && b === null)) {
      this.readout.replaceChildren();
      return;
    }
    const rows: HTMLElement[] = [];
    const cell = (v: number | null) => h("td", {}, v === null ? "–" : fmt(v, 5));
    const head = h("tr", {}, h("th", { scope: "col" }, "series"), h("th", { scope: "col" }, "A"), h("th", { scope: "col" }, "B"), h("th", { scope: "col" }, "B − A"));
    rows.push(h("tr", {}, h("th", { scope: "row" }, "time [s]"), cell(a), cell(b), cell(a !== null && b !== null ? b - a : null)));
    for (const [chart, channels, scales] of [
      [this.pos, this.posChannels, this.posScales],
      [this.ctl, this.ctlChannels, this.ctlChannels.map(() => 1)],
    ] as const) {
      chart.spec.series.forEach((s, k) => {
        const va = this.valueAt(channels[k], scales[k], a);
        const vb = this.valueAt(channels[k], scales[k], b);
        rows.push(h("tr", {}, h("th", { scope: "row" }, s.label), cell(va), cell(vb), cell(va !== null && vb !== null ? vb - va : null)));
      });
    }
    this.readout.replaceChildren(h("table", { class: "readout-table" }, h("caption", {}, "Cursor readouts"), h("thead", {}, head), h("tbody", {}, ...rows)));
  }

  setPaused(paused: boolean): void {
    this.paused = paused;
    this.pauseButton.textContent = paused ? "Live" : "Pause";
    this.pauseButton.setAttribute("aria-pressed", String(paused));
    this.element.classList.toggle("paused", paused);
    if (paused) this.drawWindow();
    else {
      this.zoomed = false;
      this.showLive();
    }
  }

  /** A decoded frame from the worker. */
  push(header: FrameHeader, columns: Float32Array[]): void {
    if (!this.ring || !this.hello) return;
    this.ring.push(header.first, header.decimation, columns, header.samples);
    this.stats.framesReceived += 1;
    this.stats.samplesReceived += header.samples;
    this.stats.dropped = header.dropped;
    this.stats.gapSamples = this.ring.gapSamples;
    this.stats.lastFrameAt = performance.now();
  }

  /** The charts' x range: seconds before the newest sample while live, the paused window or zoom. */
  private xRange(): [number, number] | null {
    if (this.live) return [-this.windowSeconds, 0];
    if (this.liveZoom) return this.liveZoom;
    if (this.zoomed || !this.hello) return null;
    const end = this.lastEnd / this.hello.sample_rate;
    return [end - this.windowSeconds, end];
  }

  private sendLive(): void {
    const cursors = [this.pos?.cursors.a, this.pos?.cursors.b].map((t) => t ?? NaN);
    this.stream.live({ on: this.live, window: this.windowSeconds, cursors });
  }

  /** Live: the worker draws the traces; the charts show the axes only (no data), redrawn on a range change. */
  private showLive(): void {
    if (!this.pos || !this.ctl) return;
    this.sendLive();
    for (const o of this.overlays) o.style.visibility = "visible";
    for (const c of [this.pos, this.ctl]) {
      c.plot.axes[0].label = "time [s] before the newest sample";
      this.showAxes(c);
    }
  }

  private showAxes(chart: Chart): void {
    const empty = [Float64Array.of(-this.windowSeconds, 0), ...chart.spec.series.map(() => [null, null])];
    chart.setData(empty as ArrayLike<number>[]);
  }

  private onDrawn(m: DrawnMessage): void {
    if (!this.live) return; // a drawing in flight when the scope paused
    this.lastEnd = m.end;
    this.workerDraws = m.draws;
    this.stats.draws = this.workerDraws + this.pageDraws;
    this.stats.points = m.points;
    for (const [id, r] of Object.entries(m.ranges ?? {})) {
      this.ranges[id] = r;
      const chart = id === "pos" ? this.pos : this.ctl;
      if (chart) this.showAxes(chart);
    }
    this.showInfo();
  }

  /** The toolbar's rate and points text: at most twice a second, and only when it changes (no layout per frame). */
  private showInfo(): void {
    const now = performance.now();
    if (!this.paused && now - this.infoAt < 500) return;
    this.infoAt = now;
    const hello = this.hello!;
    const text = `${(hello.sample_rate / hello.decimation).toLocaleString()} samples/s · ${this.stats.points} points drawn`;
    if (this.info.textContent !== text) this.info.textContent = text;
  }

  /** Paused: hand the charts the window (or zoom) from the page's ring, min/max per pixel column. */
  private drawWindow(): void {
    const ring = this.ring;
    const hello = this.hello;
    if (!ring || !hello || !this.pos || !this.ctl) return;
    this.sendLive();
    for (const o of this.overlays) o.style.visibility = "hidden";
    for (const c of [this.pos, this.ctl]) c.plot.axes[0].label = "time [s]";
    if (!ring.length) return;
    const rate = hello.sample_rate;
    const newest = ring.newest();
    if (!this.lastEnd || this.lastEnd > newest) this.lastEnd = newest;
    const [t1, t2] = this.liveZoom ?? [this.lastEnd / rate - this.windowSeconds, this.lastEnd / rate];
    const buckets = Math.max(100, Math.round(this.pos.plot.bbox.width / devicePixelRatio || 800));
    this.posSeries = extract(ring, Math.floor(t1 * rate), Math.ceil(t2 * rate), rate, this.posChannels, this.posScales, buckets, this.posSeries);
    this.ctlSeries = extract(ring, Math.floor(t1 * rate), Math.ceil(t2 * rate), rate, this.ctlChannels, this.ctlChannels.map(() => 1), buckets, this.ctlSeries);
    const view = (s: Series) => [s.x.subarray(0, s.length), ...s.ys.map((y) => y.subarray(0, s.length))];
    this.pos.setData(view(this.posSeries));
    this.ctl.setData(view(this.ctlSeries));
    this.liveZoom = null;
    this.pageDraws += 1;
    this.stats.draws = this.workerDraws + this.pageDraws;
    this.stats.points = this.posSeries.length;
    this.showInfo();
  }
}
