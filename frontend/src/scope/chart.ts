// A thin wrapper over uPlot: series with labels, units and colours, optional second y axis, measurement
// cursors A/B drawn as vertical lines, an optional log x axis, and resizing with its container.
import uPlot from "uplot";
import { axisTicks, logAxisTicks, unitLabel } from "../units";
import { paddedRange } from "./range";
import { CURSOR_COLORS } from "./traces";

export interface SeriesSpec {
  label: string;
  color: string;
  scale?: "y" | "y2";
  dash?: number[];
  width?: number;
  show?: boolean;
  /** Mark each point (a scatter over the line), whatever the chart's ``points``. */
  points?: boolean;
}

export interface ChartSpec {
  title?: string;
  xLabel: string;
  yLabel: string;
  /** The y values' unit: the axis then shows them in its fitted multiple (units.axisTicks), named in its
   * label as `yLabel [unit]`. Without it, yLabel is the whole label and the ticks are uPlot's. */
  yUnit?: string;
  y2Label?: string;
  series: SeriesSpec[];
  height?: number;
  syncKey?: string;
  /** Drag to zoom on x (default true). */
  zoom?: boolean;
  /** Extra drawing after the series (bands, stems). */
  draw?: (u: uPlot) => void;
  /** x range while live, null: auto. */
  xRange?: () => [number, number] | null;
  /** y (or y2) range set from outside (the live traces'), null: auto from the data. */
  yRange?: (scale: "y" | "y2") => [number, number] | null;
  /** Points instead of lines (stems, scatter). */
  points?: boolean;
  ariaLabel?: string;
  /** Keep an empty right axis so the plot area lines up with a chart that has a second y axis. */
  reserveRight?: boolean;
  /** The x values' SI unit: a linear axis then shows them in its fitted multiple, named in its label as
   * `xLabel [unit]`; a log axis labels each tick in engineering format with its own prefix
   * (units.logAxisTicks), its label naming the SI unit. Without it, the ticks are plain numbers. */
  xUnit?: string;
  /** A log x axis (decades, ticks labelled at 1, 2 and 5 of each); x values must be > 0. */
  xLog?: boolean;
  /** A log y axis (decades, ticks labelled at 1, 2 and 5 of each); y values must be > 0 (else null). */
  yLog?: boolean;
  /** uPlot's legend under the chart (default true); false when the page draws its own. */
  legend?: boolean;
  /** Called with the data index under the pointer (null: the pointer left the chart). */
  onCursor?: (idx: number | null) => void;
}

/** ``name [unit]``, or ``name`` alone for a dimensionless value. */
function named(name: string, unit: string): string {
  const u = unitLabel(unit);
  return u ? `${name} [${u}]` : name;
}

/** An axis whose ticks are shown in the unit fitted to their magnitude, the label naming it. */
function fittedAxis(name: string, unit: string): Partial<uPlot.Axis> {
  return {
    label: named(name, unit),
    values: (u, splits, axisIdx) => {
      const fitted = axisTicks(splits, unit);
      u.axes[axisIdx].label = named(name, fitted.label);
      return fitted.values;
    },
  };
}

/** The ticks and label of an axis of values in ``unit`` (undefined: plain numbers), linear or log. */
export function unitAxis(name: string, unit: string | undefined, log: boolean): Partial<uPlot.Axis> {
  if (log) return { label: unit === undefined ? name : named(name, unit), values: (_u: uPlot, splits: number[]) => logAxisTicks(splits, unit) };
  return unit === undefined ? { label: name } : fittedAxis(name, unit);
}

export const PALETTE = ["#1f6feb", "#d1242f", "#1a7f37", "#8250df", "#bf8700", "#0a7ea4", "#cf222e", "#57606a"];

export class Chart {
  readonly plot: uPlot;
  readonly root: HTMLElement;
  cursors: { a: number | null; b: number | null } = { a: null, b: null };
  private observer: ResizeObserver;

  constructor(
    container: HTMLElement,
    readonly spec: ChartSpec,
  ) {
    this.root = document.createElement("div");
    this.root.className = "chart";
    this.root.setAttribute("role", "img");
    this.root.setAttribute("aria-label", spec.ariaLabel ?? spec.title ?? spec.yLabel);
    container.append(this.root);
    const width = Math.max(300, container.clientWidth || 600);
    const axisColor = "#24292f";
    const grid = { stroke: "#d8dee4", width: 1 };
    const axes: uPlot.Axis[] = [
      { stroke: axisColor, grid, ticks: grid, ...unitAxis(spec.xLabel, spec.xUnit, Boolean(spec.xLog)) },
      {
        stroke: axisColor,
        grid,
        ticks: grid,
        scale: "y",
        size: 70,
        ...unitAxis(spec.yLabel, spec.yUnit, Boolean(spec.yLog)),
      },
    ];
    if (spec.y2Label) axes.push({ label: spec.y2Label, stroke: axisColor, scale: "y2", side: 1, grid: { show: false }, size: 70 });
    else if (spec.reserveRight) axes.push({ scale: "y", side: 1, grid: { show: false }, ticks: { show: false }, values: () => [], size: 70, label: "" });
    const opts: uPlot.Options = {
      title: spec.title,
      width,
      height: spec.height ?? 260,
      pxAlign: false,
      scales: {
        x: {
          time: false,
          ...(spec.xLog ? { distr: 3, log: 10 } : {}),
          range: (_u, min, max) => spec.xRange?.() ?? (min !== max ? [min, max] : spec.xLog ? [min / 2, max * 2] : [min - 1, max + 1]),
        },
        y: spec.yLog ? { distr: 3, log: 10 } : { auto: true, range: (_u, min, max) => spec.yRange?.("y") ?? paddedRange(min, max) },
        y2: { auto: true, range: (_u, min, max) => spec.yRange?.("y2") ?? paddedRange(min, max) },
      },
      cursor: {
        sync: spec.syncKey ? { key: spec.syncKey, setSeries: true } : undefined,
        drag: { x: spec.zoom !== false, y: false, setScale: spec.zoom !== false },
        points: { show: false },
      },
      legend: { live: true, show: spec.legend !== false },
      axes,
      series: [
        { label: spec.xLabel },
        ...spec.series.map((s) => ({
          label: s.label,
          stroke: s.color,
          width: s.width ?? 1.5,
          dash: s.dash,
          scale: s.scale ?? "y",
          show: s.show ?? true,
          points: spec.points || s.points ? { show: true, size: 6, fill: s.color } : { show: false },
          paths: spec.points ? () => null : undefined,
          spanGaps: false,
        })),
      ],
      hooks: {
        setCursor: [(u) => spec.onCursor?.(u.cursor.idx ?? null)],
        draw: [
          (u) => {
            spec.draw?.(u);
            this.drawCursors(u);
          },
        ],
      },
    };
    const empty: uPlot.AlignedData = [[], ...spec.series.map(() => [])] as unknown as uPlot.AlignedData;
    this.plot = new uPlot(opts, empty, this.root);
    this.observer = new ResizeObserver(() => {
      const w = Math.max(300, container.clientWidth);
      if (Math.abs(w - this.plot.width) > 2) this.plot.setSize({ width: w, height: this.plot.height });
    });
    this.observer.observe(container);
  }

  setData(data: ArrayLike<number>[], resetScales = true): void {
    this.plot.setData(data as unknown as uPlot.AlignedData, resetScales);
  }

  /** Draw the A/B cursors as dashed vertical lines. */
  private drawCursors(u: uPlot): void {
    const ctx = u.ctx;
    const { top, height } = u.bbox;
    for (const [name, t] of Object.entries(this.cursors)) {
      if (t === null) continue;
      const x = u.valToPos(t, "x", true);
      if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
      ctx.save();
      ctx.strokeStyle = CURSOR_COLORS[name === "a" ? 0 : 1];
      ctx.setLineDash([6, 4]);
      ctx.lineWidth = 1.5 * devicePixelRatio;
      ctx.beginPath();
      ctx.moveTo(x, top);
      ctx.lineTo(x, top + height);
      ctx.stroke();
      ctx.fillStyle = ctx.strokeStyle;
      ctx.font = `${12 * devicePixelRatio}px sans-serif`;
      ctx.fillText(name.toUpperCase(), x + 4, top + 14 * devicePixelRatio);
      ctx.restore();
    }
  }

  destroy(): void {
    this.observer.disconnect();
    this.plot.destroy();
    this.root.remove();
  }
}
