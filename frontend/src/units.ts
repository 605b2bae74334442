// Display units, the one place for them: SI inside, engineering format outside (a mantissa of 1 to 999
// with a unit fit to its magnitude: nm, µm, mm for lengths, an SI prefix for every other unit).

export type LengthUnit = "m" | "mm" | "um" | "nm";

const LENGTH: Record<LengthUnit, { factor: number; label: string }> = {
  m: { factor: 1, label: "m" },
  mm: { factor: 1e3, label: "mm" },
  um: { factor: 1e6, label: "µm" },
  nm: { factor: 1e9, label: "nm" },
};

/** Lengths shown finer than this (m) are 0: below every rig's sensor resolution. */
export const LENGTH_RESOLUTION = 1e-10;

export function lengthFactor(unit: LengthUnit): number {
  return LENGTH[unit]?.factor ?? 1;
}

export function lengthLabel(unit: LengthUnit): string {
  return LENGTH[unit]?.label ?? unit;
}

/** The finer unit for small errors: one step down from the position unit (mm -> um, um -> nm). */
export function finerUnit(unit: LengthUnit): LengthUnit {
  return unit === "m" ? "mm" : unit === "mm" ? "um" : "nm";
}

/** Pretty unit text for a schema unit string ("1" is dimensionless). */
export function unitLabel(unit: string | undefined): string {
  if (!unit || unit === "1") return "";
  return unit.replace("um", "µm");
}

/** ``value`` to ``digits`` significant digits, without an exponent and without trailing zeros. */
function plain(value: number, digits: number): string {
  const text = Number(value.toPrecision(digits)).toString();
  return /e/.test(text) ? value.toFixed(Math.max(0, digits - 1 - Math.floor(Math.log10(Math.abs(value))))) : text;
}

/**
 * A dimensionless number: plain between 1e-3 and 1e5, else in engineering notation (an exponent that is
 * a multiple of 3, e.g. ``1.935e6``); magnitudes below ``resolution`` are 0.
 */
export function fmt(value: number | null | undefined, digits = 4, resolution = 0): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return "–";
  const abs = Math.abs(value);
  if (abs === 0 || abs < resolution) return "0";
  if (abs >= 1e-3 && abs < 1e5) return plain(value, digits);
  const exp = Math.floor(Math.log10(abs) / 3) * 3;
  let mantissa = Number((value / 10 ** exp).toPrecision(digits));
  let e = exp;
  if (Math.abs(mantissa) >= 1000) {
    mantissa = Number((mantissa / 1000).toPrecision(digits));
    e += 3;
  }
  return `${mantissa}e${e}`;
}

const PREFIXES: [number, string][] = [
  [1e9, "G"],
  [1e6, "M"],
  [1e3, "k"],
  [1, ""],
  [1e-3, "m"],
  [1e-6, "µ"],
  [1e-9, "n"],
  [1e-12, "p"],
];

/** The power of ten (``scale``) and prefixed unit that fit ``magnitude`` (in ``unit``, SI). */
export function fitUnit(magnitude: number, unit: string): { scale: number; label: string } {
  const u = unitLabel(unit);
  if (u === "m") {
    const choices: [number, string][] = [[1, "m"], [1e-3, "mm"], [1e-6, "µm"], [1e-9, "nm"]];
    const hit = choices.find(([k]) => magnitude >= k * 0.9995) ?? choices[choices.length - 1];
    return { scale: hit[0], label: hit[1] };
  }
  if (u === "" || u === "%" || u === "rad/s" || u === "1/s") return { scale: 1, label: u };
  const hit = PREFIXES.find(([k]) => magnitude >= k * 0.9995) ?? PREFIXES[PREFIXES.length - 1];
  return { scale: hit[0], label: `${hit[1]}${u}` };
}

/**
 * A quantity in SI ``unit`` in engineering format with the unit fit to its magnitude: ``fmtSI(2.3e-6,
 * "m")`` is ``2.3 µm``, ``fmtSI(0.012, "V")`` is ``12 mV``. Magnitudes below ``resolution`` (default:
 * :data:`LENGTH_RESOLUTION` for lengths, none otherwise) show as 0 in the finest unit.
 */
export function fmtSI(value: number | null | undefined, unit: string, digits = 4, resolution?: number): string {
  if (value === null || value === undefined || !Number.isFinite(value)) return "–";
  const floor = resolution ?? (unitLabel(unit) === "m" ? LENGTH_RESOLUTION : 0);
  const abs = Math.abs(value);
  if (abs === 0 || abs < floor) {
    const finest = fitUnit(floor || 1, unit);
    return `0 ${finest.label}`.trim();
  }
  const { scale, label } = fitUnit(abs, unit);
  return `${fmt(value / scale, digits)} ${label}`.trim();
}

/** A length in m, in engineering format with nm, µm, mm or m fit to its magnitude. */
export function fmtLength(metres: number | null | undefined, digits = 4): string {
  return fmtSI(metres, "m", digits);
}

/** A time in s, in s, ms, µs or ns fit to its magnitude. */
export function fmtTime(seconds: number | null | undefined, digits = 4): string {
  return fmtSI(seconds, "s", digits, 1e-12);
}

/** A level in dB to 0.01 dB: a log unit reads in fixed decimals, not in significant digits. */
export function fmtDb(db: number | null | undefined): string {
  if (db === null || db === undefined || !Number.isFinite(db)) return "–";
  return `${(Math.abs(db) < 0.005 ? 0 : db).toFixed(2)} dB`;
}

/** An angle in degrees to 0.1°. */
export function fmtDeg(deg: number | null | undefined): string {
  if (deg === null || deg === undefined || !Number.isFinite(deg)) return "–";
  return `${(Math.abs(deg) < 0.05 ? 0 : deg).toFixed(1)}°`;
}

/** A length in m as a bare number in the fixed display ``unit`` (a table column or an input's text). */
export function inUnit(metres: number | null | undefined, unit: LengthUnit, digits = 4): string {
  if (metres === null || metres === undefined || !Number.isFinite(metres)) return "–";
  return fmt(metres * lengthFactor(unit), digits, LENGTH_RESOLUTION * lengthFactor(unit));
}

/**
 * Axis ticks for values in SI ``unit``: one unit fit to the axis' largest tick, and each tick's text in it,
 * with enough decimals to tell neighbouring ticks apart (never a row of "0").
 */
export function axisTicks(ticks: number[], unit: string): { label: string; values: string[] } {
  const finite = ticks.filter(Number.isFinite);
  const top = Math.max(0, ...finite.map(Math.abs));
  const { scale, label } = fitUnit(top || 1, unit);
  const scaled = ticks.map((t) => t / scale);
  const steps = scaled.slice(1).map((v, i) => Math.abs(v - scaled[i])).filter((d) => d > 0);
  const step = steps.length ? Math.min(...steps) : 1;
  const decimals = Math.min(12, Math.max(0, -Math.floor(Math.log10(step) + 1e-9)));
  return { label, values: scaled.map((v) => (Number.isFinite(v) ? (Math.abs(v) < step / 1e6 ? 0 : v).toFixed(decimals) : "")) };
}

/**
 * Tick labels of a log axis: the ticks at 1, 2 and 5 of each decade (every tick when the axis spans less
 * than a decade), the others blank, so that the labels never run into each other. With the values' SI
 * ``unit``, each label is in engineering format with its own prefixed unit (``200 pm``, ``1 nm``), since
 * one unit cannot fit decades apart; without, a plain number.
 */
export function logAxisTicks(ticks: number[], unit?: string): string[] {
  const finite = ticks.filter((t) => Number.isFinite(t) && t > 0);
  const narrow = finite.length > 0 && Math.max(...finite) / Math.min(...finite) < 10;
  return ticks.map((t) => {
    if (!Number.isFinite(t) || t <= 0) return "";
    const lead = Math.round(t / 10 ** Math.floor(Math.log10(t) + 1e-9));
    if (!(narrow || lead === 1 || lead === 2 || lead === 5)) return "";
    return unit === undefined ? fmt(t, 3) : fmtSI(t, unit, 3, 0);
  });
}

const NUMBER = String.raw`[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?`;
const METRES = new RegExp(String.raw`(${NUMBER}) m\b`, "g");
const METRE_RANGE = new RegExp(String.raw`\[(${NUMBER}), (${NUMBER})\] m\b`, "g");

/** A service message with its lengths in metres (``2e-06 m``, ``[-0.001, 0.001] m``) rewritten by
 * :func:`fmtLength`, so that no message mixes m and µm. */
export function humanise(message: string): string {
  return message
    .replace(METRE_RANGE, (_, a: string, b: string) => `[${fmtLength(Number(a))}, ${fmtLength(Number(b))}]`)
    .replace(METRES, (_, v: string) => fmtLength(Number(v)));
}
