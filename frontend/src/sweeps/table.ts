// The sweep table's pure logic: which varied fields form a grid, a metric on the cells of two of them
// (unstable and error cells kept apart), histogram bins, a colour scale and the columns' units.
import { fmt, fmtSI, unitLabel } from "../units";

/** A cell: a number, name or flag, a whole list-valued field's list, an error, or nothing. */
export type Value = number | string | boolean | null | unknown[] | { field: string; message: string } | undefined;
export type Row = Record<string, Value>;

export interface Axis {
  path: string;
  /** The distinct values in ascending order (numbers first, then others by their text). */
  values: Value[];
  /** Every value a number > 0 and the ratios of neighbours more even than their differences. */
  log: boolean;
}

/** A value that is not a number as text: a list as its JSON. */
export function valueText(value: Value): string {
  return typeof value === "object" && value !== null ? JSON.stringify(value) : String(value);
}

function compare(a: Value, b: Value): number {
  if (typeof a === "number" && typeof b === "number") return a - b;
  if (typeof a === "number") return -1;
  if (typeof b === "number") return 1;
  return valueText(a).localeCompare(valueText(b));
}

function spread(steps: number[]): number {
  const mean = steps.reduce((s, v) => s + v, 0) / steps.length;
  return Math.sqrt(steps.reduce((s, v) => s + (v - mean) ** 2, 0) / steps.length) / Math.abs(mean);
}

/** Whether ascending numbers read better on a log axis: all > 0, spanning more than a decade, and more
 * evenly spaced in log than in linear. */
export function logSpaced(values: number[]): boolean {
  if (values.length < 3 || values.some((v) => !(v > 0))) return false;
  if (values[values.length - 1] / values[0] < 10) return false;
  const lin = values.slice(1).map((v, i) => v - values[i]);
  const log = values.slice(1).map((v, i) => Math.log(v / values[i]));
  return spread(log) < spread(lin);
}

/** Each varied field's distinct values; a field is a grid axis when it has few values repeated over the rows. */
export function axesOf(rows: Row[], paths: string[]): Axis[] {
  return paths.map((path) => {
    const seen = new Map<string, Value>();
    for (const r of rows) seen.set(JSON.stringify(r[path] ?? null), r[path] ?? null);
    const values = [...seen.values()].sort(compare);
    const numbers = values.filter((v): v is number => typeof v === "number");
    return { path, values, log: numbers.length === values.length && logSpaced(numbers) };
  });
}

/** The fields that form a grid: at least 2 values, each seen on more than one row (a random draw is not). */
export function gridAxes(rows: Row[], paths: string[]): Axis[] {
  return axesOf(rows, paths).filter((a) => a.values.length >= 2 && a.values.length < rows.length);
}

export type CellState = "ok" | "unstable" | "error" | "undefined" | "missing";

export interface Cell {
  /** Column (x value's index) and row (y value's index). */
  i: number;
  j: number;
  state: CellState;
  /** The metric (SI), null unless ``ok`` or ``unstable`` with a value; the mean where several rows share the cell. */
  value: number | null;
  /** Rows in the cell. */
  n: number;
  /** The first error's message, for the tooltip. */
  message?: string;
}

/**
 * The metric on the cells of x × y: a cell is ``error`` when any of its rows has an error, else
 * ``unstable`` when any row is unstable (its value kept for the tooltip), ``undefined`` when the
 * metric is null on every row, ``missing`` when no row has been computed yet, else ``ok`` with the mean.
 */
export function heatmapCells(rows: Row[], x: Axis, y: Axis, metric: string): Cell[] {
  const key = (v: Value) => JSON.stringify(v ?? null);
  const xi = new Map(x.values.map((v, i) => [key(v), i]));
  const yi = new Map(y.values.map((v, j) => [key(v), j]));
  const groups = new Map<number, Row[]>();
  for (const r of rows) {
    const i = xi.get(key(r[x.path]));
    const j = yi.get(key(r[y.path]));
    if (i === undefined || j === undefined) continue;
    const k = j * x.values.length + i;
    groups.set(k, [...(groups.get(k) ?? []), r]);
  }
  const cells: Cell[] = [];
  for (let j = 0; j < y.values.length; j++) {
    for (let i = 0; i < x.values.length; i++) {
      const group = groups.get(j * x.values.length + i) ?? [];
      const numbers = group.map((r) => r[metric]).filter((v): v is number => typeof v === "number" && Number.isFinite(v));
      const value = numbers.length ? numbers.reduce((s, v) => s + v, 0) / numbers.length : null;
      const failed = group.find((r) => r.error);
      let state: CellState = "ok";
      if (!group.length) state = "missing";
      else if (failed) state = "error";
      else if (group.some((r) => r.stable === false)) state = "unstable";
      else if (value === null) state = "undefined";
      const error = failed?.error as { message?: string } | undefined;
      cells.push({ i, j, state, value: state === "error" ? null : value, n: group.length, message: error?.message });
    }
  }
  return cells;
}

/** The range of the ``ok`` cells' values (the colour scale's), or null when there is none. */
export function valueRange(cells: Cell[]): [number, number] | null {
  const v = cells.filter((c) => c.state === "ok" && c.value !== null).map((c) => c.value as number);
  return v.length ? [Math.min(...v), Math.max(...v)] : null;
}

/** A colour for ``t`` in 0..1 on a perceptually ordered blue-green-yellow scale (viridis, 5 stops). */
export function colourAt(t: number): string {
  const stops = [
    [68, 1, 84],
    [59, 82, 139],
    [33, 145, 140],
    [94, 201, 98],
    [253, 231, 37],
  ];
  const s = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (stops.length - 1);
  const k = Math.min(stops.length - 2, Math.floor(s));
  const f = s - k;
  const c = stops[k].map((a, n) => Math.round(a + (stops[k + 1][n] - a) * f));
  return `rgb(${c[0]}, ${c[1]}, ${c[2]})`;
}

/** Whether a colour scale over ``range`` reads better in log: both ends > 0, more than two decades apart. */
export function logRange(range: [number, number]): boolean {
  return range[0] > 0 && range[1] / range[0] > 100;
}

/** Where ``value`` sits in ``range`` (0..1), in log when ``log`` and both ends are > 0. */
export function scaleOf(value: number, range: [number, number], log = false): number {
  const [lo, hi] = range;
  if (hi === lo) return 0.5;
  if (log && lo > 0) return Math.log(value / lo) / Math.log(hi / lo);
  return (value - lo) / (hi - lo);
}

export interface Bins {
  /** Left edges and the last right edge: ``edges.length === counts.length + 1``. */
  edges: number[];
  counts: number[];
}

/** ``bins`` equal-width bins over the finite values (the last bin closed); one bin around a constant. */
export function histogram(values: number[], bins: number): Bins {
  const v = values.filter(Number.isFinite);
  if (!v.length) return { edges: [], counts: [] };
  const lo = Math.min(...v);
  const hi = Math.max(...v);
  if (lo === hi) {
    const pad = Math.abs(lo) * 0.05 || 1;
    return { edges: [lo - pad, hi + pad], counts: [v.length] };
  }
  const n = Math.max(1, Math.floor(bins));
  const width = (hi - lo) / n;
  const counts = new Array<number>(n).fill(0);
  for (const x of v) counts[Math.min(n - 1, Math.floor((x - lo) / width))] += 1;
  const edges = counts.map((_, k) => lo + k * width);
  edges.push(hi);
  return { edges, counts };
}

/** Bins by the square-root rule, 5 to 50. */
export function binCount(n: number): number {
  return Math.min(50, Math.max(5, Math.round(Math.sqrt(n))));
}

/** A column's heading with its unit: ``rmse [m]``, ``controller.params.kp`` (dimensionless), ``controller.params.ki [1/s]``. */
export function heading(column: string, units: Record<string, string>): string {
  const u = unitLabel(units[column]);
  return u ? `${column} [${u}]` : column;
}

/** A cell's text: a quantity in engineering format with its unit, a flag or name as it is, a list as JSON,
 * an error's field. */
export function cellText(value: Value, unit: string | undefined): string {
  if (value === null || value === undefined) return "–";
  if (typeof value === "number") {
    if (!unit || unit === "1") return fmt(value);
    // a compound unit (m/s^2) takes no prefix; a percentage's round-off (1e-14 %) reads 0
    if (/[/^]/.test(unit) && unit !== "1/s") return `${fmt(value)} ${unitLabel(unit)}`;
    return fmtSI(value, unit, 4, unit === "%" ? 1e-9 : undefined);
  }
  if (Array.isArray(value)) return valueText(value);
  if (typeof value === "object") return `${value.field}: ${value.message}`;
  return String(value);
}
