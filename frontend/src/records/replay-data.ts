// What the replay overlay draws and tabulates of POST /api/replays' answer: the measured and the
// simulated position from the step on (ms, the rig's display unit), the model error (measured minus
// simulated, the finer unit), and both traces' step metrics side by side with the model error's size.
import type { components } from "../api/schema";
import { finerUnit, fmt, fmtSI, fmtTime, lengthFactor, lengthLabel, type LengthUnit } from "../units";

type Replay = components["schemas"]["ReplayOut"];
type Summary = components["schemas"]["StepSummary"];

export interface ReplayTraces {
  /** ms from the step. */
  t: number[];
  /** Position in the display unit. */
  measured: number[];
  simulated: number[];
  /** Measured minus simulated, in ``errorUnit``. */
  error: number[];
  unit: string;
  errorUnit: string;
}

/** The traces of ``r`` in the rig's display ``unit`` (the error in the finer one). */
export function replayTraces(r: Replay, unit: LengthUnit): ReplayTraces {
  const f = lengthFactor(unit);
  const fine = finerUnit(unit);
  const ff = lengthFactor(fine);
  return {
    t: r.t.map((t) => t * 1e3),
    measured: r.measured.map((y) => y * f),
    simulated: r.simulated.map((y) => y * f),
    error: r.model_error.map((e) => e * ff),
    unit: lengthLabel(unit),
    errorUnit: lengthLabel(fine),
  };
}

export interface ReplayRow {
  key: string;
  /** The quantity and its unit. */
  label: string;
  measured: string;
  simulated: string;
}

const METRICS: { key: keyof Summary; label: string; text: (v: number | null | undefined) => string }[] = [
  { key: "overshoot_percent", label: "overshoot [%]", text: (v) => fmt(v, 3) },
  { key: "settling_time", label: "settling time", text: (v) => fmtTime(v) },
  { key: "steady_state_error", label: "steady-state error", text: (v) => fmtSI(v, "m") },
  { key: "rmse", label: "RMSE against the set point", text: (v) => fmtSI(v, "m") },
];

/** The step metrics of the measured and the simulated trace, one row each. */
export function replayRows(r: Replay): ReplayRow[] {
  const m = r.metrics.measured;
  const s = r.metrics.simulated;
  return METRICS.map(({ key, label, text }) => ({ key, label, measured: text(m?.[key]), simulated: text(s?.[key]) }));
}

/** How far the model is from the measurement: rms and largest |model error| after the step. */
export function modelErrorText(r: Replay): string {
  return `model error (measured − simulated): rms ${fmtSI(r.rms_error, "m")}, largest ${fmtSI(r.max_error, "m")}` + (r.tripped ? "; the simulation diverged before the record's end" : "");
}

/** The model a replay ran, in words: the rig's nominal model, or an identification's fitted parameters. */
export function modelLabel(identification: number | null, names: string[] = []): string {
  return identification === null ? "nominal (the rig's model)" : `identification #${identification}'s fit${names.length ? ` (${names.join(", ")})` : ""}`;
}
