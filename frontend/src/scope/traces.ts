// The live traces, drawn in the stream worker on the scope's OffscreenCanvases: per device-pixel column
// the first, lowest, highest and last sample of each series (peaks survive any window), y ranges that
// change only when the data leaves them (so the page redraws its axes rarely), and cursors A/B.
import { paddedRange } from "./range";
import type { SampleRing } from "./ring";

/** One drawn series: a ring channel, its scale factor to display units and its style. */
export interface TraceSpec {
  channel: number;
  factor: number;
  scale: "y" | "y2";
  color: string;
  width: number;
  dash?: number[];
}

/** What the page tells the worker about one chart's plot area (device pixels). */
export interface ViewSpec {
  width: number;
  height: number;
  dpr: number;
  series: TraceSpec[];
}

export type Ranges = Partial<Record<"y" | "y2", [number, number]>>;

/**
 * The displayed range for data spanning [lo, hi]: the data's padded range widened by a tenth each side,
 * or ``current`` while that holds the data and is at most three times as wide as the new one would be.
 */
export function holdRange(current: [number, number] | undefined, lo: number, hi: number): [number, number] {
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return current ?? [-1, 1];
  const [a, b] = paddedRange(lo, hi);
  const pad = (b - a) * 0.1;
  if (current && lo >= current[0] && hi <= current[1] && (b - a + 2 * pad) * 3 >= current[1] - current[0]) return current;
  return [a - pad, b + pad];
}

/** Smallest and largest finite value of ``channel`` (times ``factor``) over logical positions [s, e). */
function extent(ring: SampleRing, channel: number, factor: number, s: number, e: number): [number, number] {
  const col = ring.columns[channel];
  let lo = Infinity;
  let hi = -Infinity;
  for (let i = s; i < e; i++) {
    const v = col[ring.at(i)];
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return factor >= 0 ? [lo * factor, hi * factor] : [hi * factor, lo * factor];
}

/** The minimal drawing API the traces use (an OffscreenCanvasRenderingContext2D, or a recorder in tests). */
export type TraceContext = Pick<
  OffscreenCanvasRenderingContext2D,
  "clearRect" | "beginPath" | "moveTo" | "lineTo" | "stroke" | "setLineDash" | "fillText" | "save" | "restore"
> & { strokeStyle: unknown; fillStyle: unknown; lineWidth: number; font: string };

/** One chart's traces: draws a window of the ring and keeps its y ranges. */
export class TraceView {
  ranges: Ranges = {};

  constructor(
    readonly ctx: TraceContext,
    public spec: ViewSpec,
  ) {}

  /**
   * Draw the samples with index in (end - span, end] and cursors at sample indices ``cursors``.
   * Returns whether a y range changed (the page must redraw its axes) and the points drawn per series.
   */
  draw(ring: SampleRing, end: number, span: number, cursors: number[]): { changed: boolean; points: number } {
    const { width: w, height: hpx, dpr, series } = this.spec;
    const ctx = this.ctx;
    ctx.clearRect(0, 0, w, hpx);
    const s = ring.lowerBound(end - span + 1);
    const e = ring.lowerBound(end + 1);
    let changed = false;
    for (const key of ["y", "y2"] as const) {
      let lo = Infinity;
      let hi = -Infinity;
      for (const t of series) {
        if (t.scale !== key) continue;
        const [a, b] = extent(ring, t.channel, t.factor, s, e);
        lo = Math.min(lo, a);
        hi = Math.max(hi, b);
      }
      if (lo > hi) continue;
      const r = holdRange(this.ranges[key], lo, hi);
      if (r !== this.ranges[key]) {
        this.ranges[key] = r;
        changed = true;
      }
    }
    let points = 0;
    const xOf = (idx: number) => ((idx - (end - span)) / span) * w;
    for (const t of series) {
      const range = this.ranges[t.scale];
      if (!range) continue;
      const ky = -hpx / (range[1] - range[0]);
      const y0 = hpx - range[0] * ky; // y_px = y0 + v * factor * ky
      const k = t.factor * ky;
      ctx.beginPath();
      ctx.strokeStyle = t.color;
      ctx.lineWidth = t.width * dpr;
      ctx.setLineDash(t.dash ? t.dash.map((d) => d * dpr) : []);
      points += this.path(ring, t.channel, s, e, xOf, y0, k);
      ctx.stroke();
    }
    ctx.setLineDash([]);
    this.drawCursors(cursors.map(xOf));
    return { changed, points: series.length ? Math.round(points / series.length) : 0 };
  }

  /** Polyline of one channel, min/max per pixel column; returns the vertices drawn. */
  private path(ring: SampleRing, channel: number, s: number, e: number, xOf: (i: number) => number, y0: number, k: number): number {
    const col = ring.columns[channel];
    const ctx = this.ctx;
    let n = 0;
    let column = -1;
    let first = 0;
    let last = 0;
    let lo = 0;
    let hi = 0;
    let count = 0;
    let x1 = 0;
    let started = false;
    const flush = () => {
      if (!count) return;
      if (count === 1) {
        if (started) ctx.lineTo(x1, y0 + first * k);
        else ctx.moveTo(x1, y0 + first * k);
        n += 1;
      } else {
        const x = column + 0.5;
        if (started) ctx.lineTo(x, y0 + first * k);
        else ctx.moveTo(x, y0 + first * k);
        ctx.lineTo(x, y0 + lo * k);
        ctx.lineTo(x, y0 + hi * k);
        ctx.lineTo(x, y0 + last * k);
        n += 4;
      }
      started = true;
    };
    for (let i = s; i < e; i++) {
      const p = ring.at(i);
      const v = col[p];
      if (!Number.isFinite(v)) {
        flush(); // a gap: lift the pen
        count = 0;
        started = false;
        continue;
      }
      const x = xOf(ring.index[p]);
      const c = Math.floor(x);
      if (c !== column || !count) {
        flush();
        column = c;
        first = lo = hi = v;
        count = 0;
        x1 = x;
      }
      if (v < lo) lo = v;
      if (v > hi) hi = v;
      last = v;
      count += 1;
    }
    flush();
    return n;
  }

  private drawCursors(xs: number[]): void {
    const ctx = this.ctx;
    const { height, dpr } = this.spec;
    xs.forEach((x, i) => {
      if (!Number.isFinite(x) || x < 0 || x > this.spec.width) return;
      ctx.save();
      ctx.strokeStyle = ctx.fillStyle = CURSOR_COLORS[i];
      ctx.setLineDash([6 * dpr, 4 * dpr]);
      ctx.lineWidth = 1.5 * dpr;
      ctx.beginPath();
      ctx.moveTo(x, 0);
      ctx.lineTo(x, height);
      ctx.stroke();
      ctx.font = `${12 * dpr}px sans-serif`;
      ctx.fillText(i === 0 ? "A" : "B", x + 4, 14 * dpr);
      ctx.restore();
    });
  }
}

/** Colours of cursors A and B (the same in chart.ts's paused drawing). */
export const CURSOR_COLORS = ["#953800", "#0550ae"];
