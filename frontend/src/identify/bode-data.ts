// What the Bode view draws of an identification's answer, for one chosen response: the measured curve
// (split where the coherence is below 0.9, so those points can be greyed), the fitted model's response
// (only for the response the fit is of), the rig model's nominal response (plant and closed loop), the
// margins' marks on the loop gain, and the readout at a frequency.
import type { components } from "../api/schema";
import { fmt, fmtDb, fmtDeg, fmtSI } from "../units";

type Result = components["schemas"]["IdentifyResult"];
type Bode = components["schemas"]["Bode"];

export type ResponseKey = "plant" | "closed_loop" | "loop_gain" | "sensitivity";
export type CurveKey = "measured" | "poor" | "fitted" | "nominal";

export const RESPONSES: { key: ResponseKey; symbol: string; label: string }[] = [
  { key: "plant", symbol: "P", label: "plant P (position / plant input)" },
  { key: "closed_loop", symbol: "T", label: "closed loop T (position / set point)" },
  { key: "loop_gain", symbol: "L", label: "loop gain L = C·P" },
  { key: "sensitivity", symbol: "S", label: "sensitivity S = 1 / (1 + L)" },
];

/** Coherence (0-1) below which a measured point is not to be trusted. */
export const COHERENCE_THRESHOLD = 0.9;

export interface Curve {
  key: CurveKey;
  label: string;
  /** dB, deg; null where there is no value (non-finite, or the other part of a split curve). */
  magnitude: (number | null)[];
  phase: (number | null)[];
}

export interface MarginMarks {
  /** Gain crossover (|L| = 0 dB): Hz, the phase there (deg), the -180° (+ k 360°) line it is measured from,
   * and the phase margin (deg). */
  crossover: { frequency: number; phase: number; reference: number; margin: number | null } | null;
  /** Phase crossover (∠L = -180° + k 360°): Hz, the magnitude there (dB), and the gain margin (dB). */
  phaseCrossover: { frequency: number; magnitude: number; reference: number; margin: number } | null;
}

export interface BodeView {
  response: ResponseKey;
  symbol: string;
  /** The response in words: ``closed loop T (position / set point)``. */
  label: string;
  /** The response's unit (m/m, m/V), "" for the dimensionless loop gain and sensitivity. */
  unit: string;
  /** Hz, ascending, > 0. */
  frequency: number[];
  /** 0-1, of the closed loop. */
  coherence: (number | null)[];
  /** The measured response, whole (the readout's). */
  measured: Curve;
  /** In drawing order: measured (coherence ≥ 0.9), measured (< 0.9), fitted, nominal (the last two when
   * they exist for this response). */
  curves: Curve[];
  margins: MarginMarks | null;
}

const finite = (v: number | null | undefined): v is number => v !== null && v !== undefined && Number.isFinite(v);

/** ``values`` where ``keep(i)``, else null. */
const where = (values: (number | null)[], keep: (i: number) => boolean) => values.map((v, i) => (keep(i) ? v : null));

/** The unit of a response's magnitude as the answer names it ("" for loop gain and sensitivity). */
function responseUnit(result: Result, response: ResponseKey): string {
  return response === "plant" || response === "closed_loop" ? result.units[response] ?? "" : "";
}

/** The Bode view of ``response``; rows with no usable frequency are left out. */
export function bodeView(result: Result, response: ResponseKey): BodeView {
  const rows = result.frequencies
    .map((f, i) => ({ f, i }))
    .filter((r): r is { f: number; i: number } => finite(r.f) && r.f > 0)
    .sort((a, b) => a.f - b.f);
  const pick = <T>(values: T[]) => rows.map((r) => values[r.i] ?? null);
  const curve = (key: CurveKey, label: string, b: Bode): Curve => ({ key, label, magnitude: pick(b.magnitude_db), phase: pick(b.phase_deg) });
  const coherence = pick(result.coherence);
  const good = (i: number) => finite(coherence[i]) && coherence[i]! >= COHERENCE_THRESHOLD;
  // a poor point's neighbours belong to both parts, so that the two lines join
  const poor = (i: number) => !good(i) || (i > 0 && !good(i - 1)) || (i < rows.length - 1 && !good(i + 1));
  const meta = RESPONSES.find((r) => r.key === response)!;
  const measured = curve("measured", "measured", result[response]);
  const curves: Curve[] = [
    { ...measured, magnitude: where(measured.magnitude, good), phase: where(measured.phase, good) },
    { key: "poor", label: `measured, coherence < ${COHERENCE_THRESHOLD}`, magnitude: where(measured.magnitude, poor), phase: where(measured.phase, poor) },
  ];
  if (result.fit.of === response) curves.push(curve("fitted", `fitted model (${result.fit.modes.length} mode${result.fit.modes.length === 1 ? "" : "s"})`, result.fitted));
  if (response === "plant" || response === "closed_loop") curves.push(curve("nominal", "nominal (the rig's model)", result.nominal[response]));
  const frequency = rows.map((r) => r.f);
  return {
    response,
    symbol: meta.symbol,
    label: meta.label,
    unit: responseUnit(result, response),
    frequency,
    coherence,
    measured,
    curves,
    margins: response === "loop_gain" ? marginMarks(frequency, measured, result.margins) : null,
  };
}

/** ``ys`` at ``x`` between neighbouring points, linear in log10(x) (a Bode plot's x). */
function atLogX(xs: number[], ys: (number | null)[], x: number): number | null {
  for (let i = 0; i + 1 < xs.length; i++) {
    if (xs[i] <= x && x <= xs[i + 1]) {
      const a = ys[i];
      const b = ys[i + 1];
      if (!finite(a) || !finite(b)) return finite(a) ? a : finite(b) ? b : null;
      const w = xs[i + 1] === xs[i] ? 0 : Math.log10(x / xs[i]) / Math.log10(xs[i + 1] / xs[i]);
      return a + w * (b - a);
    }
  }
  return null;
}

/** The -180° + k 360° line nearest to ``phase`` (deg). */
const minus180 = (phase: number) => -180 + 360 * Math.round((phase + 180) / 360);

/**
 * Where the margins are read on the loop gain: the phase at the service's crossover frequency, and the
 * phase crossover (∠L through -180° + k 360°, interpolated in log f) whose |L| matches the service's gain
 * margin best. The margins' values are the service's; this only places them.
 */
export function marginMarks(frequency: number[], loopGain: Pick<Curve, "magnitude" | "phase">, margins: components["schemas"]["Margins"]): MarginMarks {
  let crossover: MarginMarks["crossover"] = null;
  const fc = margins.crossover_hz;
  if (finite(fc)) {
    const phase = atLogX(frequency, loopGain.phase, fc);
    if (phase !== null) crossover = { frequency: fc, phase, reference: minus180(phase), margin: finite(margins.phase_margin_deg) ? margins.phase_margin_deg : null };
  }
  let phaseCrossover: MarginMarks["phaseCrossover"] = null;
  const gm = margins.gain_margin_db;
  if (finite(gm)) {
    for (let i = 0; i + 1 < frequency.length; i++) {
      const a = loopGain.phase[i];
      const b = loopGain.phase[i + 1];
      if (!finite(a) || !finite(b)) continue;
      const line = minus180((a + b) / 2);
      if ((a - line) * (b - line) > 0 || a === b) continue;
      const w = (line - a) / (b - a);
      const f = frequency[i] * (frequency[i + 1] / frequency[i]) ** w;
      const magnitude = atLogX(frequency, loopGain.magnitude, f);
      if (magnitude === null) continue;
      if (!phaseCrossover || Math.abs(-magnitude - gm) < Math.abs(-phaseCrossover.magnitude - gm)) phaseCrossover = { frequency: f, magnitude, reference: line, margin: gm };
    }
  }
  return { crossover, phaseCrossover };
}

export interface Readout {
  /** Hz */
  frequency: number;
  /** 0-1 */
  coherence: number | null;
  /** The coherence is below the threshold: the measured values are not to be trusted. */
  poor: boolean;
  /** dB, deg of each curve at the frequency (measured whole, then fitted and nominal where drawn). */
  rows: { key: CurveKey; label: string; magnitude: number | null; phase: number | null }[];
}

/** The values at data index ``idx`` (the frequency under the pointer), or null outside the data. */
export function readoutAt(view: BodeView, idx: number | null): Readout | null {
  if (idx === null || idx < 0 || idx >= view.frequency.length) return null;
  const coherence = view.coherence[idx];
  const rows = [view.measured, ...view.curves.filter((c) => c.key === "fitted" || c.key === "nominal")].map((c) => ({
    key: c.key,
    label: c.label,
    magnitude: c.magnitude[idx],
    phase: c.phase[idx],
  }));
  return { frequency: view.frequency[idx], coherence: finite(coherence) ? coherence : null, poor: !(finite(coherence) && coherence >= COHERENCE_THRESHOLD), rows };
}

/** A readout in one line: ``f = 123.4 Hz: |T| = -3.01 dB, ∠T = -45.2°, coherence 0.998``. */
export function readoutText(view: BodeView, r: Readout): string {
  const m = r.rows[0];
  const others = r.rows.slice(1).map((o) => `${o.key}: ${fmtDb(o.magnitude)}, ${fmtDeg(o.phase)}`);
  return (
    `f = ${fmtSI(r.frequency, "Hz")}: |${view.symbol}| = ${fmtDb(m.magnitude)}, ∠${view.symbol} = ${fmtDeg(m.phase)}, coherence ${fmt(r.coherence, 3)}` +
    (r.poor ? " (below 0.9: not to be trusted)" : "") +
    (others.length ? ` — ${others.join("; ")}` : "")
  );
}
