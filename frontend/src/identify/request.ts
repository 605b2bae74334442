// The identification form as typed -> the IdentificationSpec the service takes (SI units), and the unit of
// the excitation's amplitude, which follows the injection point: m at the set point (shown in the rig's
// display unit), the plant input's unit (the rig's input_units) at the plant input.
import type { components } from "../api/schema";
import { parseNumber } from "../form/schema-form";
import type { RigStatus } from "../api/types";
import { fmtSI, lengthFactor, lengthLabel, unitLabel, type LengthUnit } from "../units";

export type IdentificationSpec = components["schemas"]["IdentificationSpec"];
export type ExcitationKind = IdentificationSpec["excitation"]["kind"];
export type Injection = IdentificationSpec["excitation"]["injection"];
export type FitOf = "plant" | "closed_loop";

/** The form's fields as typed (numbers as text); ``amplitude`` is in :func:`amplitudeUnit`'s unit. */
export interface IdentifyForm {
  kind: ExcitationKind;
  injection: Injection;
  amplitude: string;
  /** Band, Hz. */
  fMin: string;
  fMax: string;
  /** s */
  duration: string;
  /** Chirp sweeps, multisine or PRBS periods. */
  periods: string;
  /** Frequencies of a stepped sine. */
  points: string;
  /** "auto" or 1-8. */
  modes: string;
  /** "" lets the service choose (closed loop at the set point, plant at the plant input). */
  of: "" | FitOf;
  /** Log-spaced frequencies reported (chirp, PRBS). */
  reported: string;
  /** Plant parameters to fit to the recorded traces, names separated by commas ("": none). */
  parameters: string;
}

/** A form field by the key the service's 422 names it with (its ``loc`` without "body"). */
export type FieldKey =
  | "excitation.kind"
  | "excitation.injection"
  | "excitation.amplitude"
  | "excitation.f_min"
  | "excitation.f_max"
  | "excitation.duration"
  | "excitation.periods"
  | "excitation.points"
  | "fit.modes"
  | "fit.of"
  | "fit.parameters"
  | "points";

export const KINDS: { value: ExcitationKind; label: string }[] = [
  { value: "chirp", label: "chirp (log swept sine)" },
  { value: "multisine", label: "multisine (periodic)" },
  { value: "prbs", label: "PRBS" },
  { value: "stepped_sine", label: "stepped sine" },
];

/** Which of the optional fields a kind uses: periods (chirp, multisine, PRBS), stepped-sine points, and
 * the number of reported frequencies (chirp and PRBS; a multisine reports its lines, a stepped sine its points). */
export function fieldsFor(kind: ExcitationKind): { periods: boolean; points: boolean; reported: boolean } {
  return { periods: kind !== "stepped_sine", points: kind === "stepped_sine", reported: kind === "chirp" || kind === "prbs" };
}

/** The service's defaults for the fields a kind does not use. */
const DEFAULT_PERIODS = 4;
const DEFAULT_POINTS = 30;
const DEFAULT_REPORTED = 200;

/** The amplitude's unit at ``injection``: ``si`` the service's unit, ``label`` the shown one, ``factor``
 * from SI to the shown number. Lengths are shown in the rig's display unit. */
export function amplitudeUnit(status: Pick<RigStatus, "input_units" | "display_unit">, injection: Injection): { si: string; label: string; factor: number } {
  const si = injection === "setpoint" ? "m" : status.input_units[0] ?? "1";
  if (si === "m") {
    const unit = status.display_unit as LengthUnit;
    return { si, label: lengthLabel(unit), factor: lengthFactor(unit) };
  }
  return { si, label: unitLabel(si), factor: 1 };
}

/** A starting amplitude (SI): a tenth of the room between the set point and the nearer end of the travel
 * at the set point (and at a length-referred plant input); one unit of a plant input in another unit (V). */
export function defaultAmplitude(status: Pick<RigStatus, "input_units" | "display_unit" | "travel" | "setpoint">, injection: Injection): number {
  if (amplitudeUnit(status, injection).si !== "m") return 1;
  const room = Math.min(status.travel[1] - status.setpoint, status.setpoint - status.travel[0]);
  const a = 0.1 * (room > 0 ? room : status.travel[1] - status.travel[0]);
  return Number(a.toPrecision(1));
}

/** The form for a rig: its defaults (a band up to a fifth of the sample rate, at most 2 kHz). */
export function defaultForm(status: Pick<RigStatus, "input_units" | "display_unit" | "travel" | "setpoint" | "sample_rate">): IdentifyForm {
  const injection: Injection = "setpoint";
  const unit = amplitudeUnit(status, injection);
  return {
    kind: "multisine",
    injection,
    amplitude: String(Number((defaultAmplitude(status, injection) * unit.factor).toPrecision(6))),
    fMin: "10",
    fMax: String(Math.min(2000, status.sample_rate / 5)),
    duration: "4",
    periods: "8",
    points: String(DEFAULT_POINTS),
    modes: "auto",
    of: "",
    reported: String(DEFAULT_REPORTED),
    parameters: "",
  };
}

/** The rig facts the checks need: its sample rate (Hz) and the amplitude's unit. */
export interface RequestContext {
  sampleRate: number;
  amplitude: { label: string; factor: number };
}

/**
 * The request body for the form, or the fields' errors (keyed like the service's 422). Only what the
 * form alone can tell is checked here (numbers, order of the band, Nyquist, whole counts); the travel, the
 * clamps and the slew limits are the service's to check.
 */
export function buildRequest(form: IdentifyForm, rig: RequestContext): { body: IdentificationSpec; errors?: undefined } | { body?: undefined; errors: Partial<Record<FieldKey, string>> } {
  const errors: Partial<Record<FieldKey, string>> = {};
  const uses = fieldsFor(form.kind);
  const positive = (key: FieldKey, text: string): number => {
    const v = parseNumber(text);
    if (v === null) errors[key] = text.trim() ? "not a number" : "a value is required";
    else if (v <= 0) errors[key] = "must be > 0";
    return v ?? NaN;
  };
  const count = (key: FieldKey, text: string, min: number): number => {
    const v = parseNumber(text);
    if (v === null || !Number.isInteger(v)) errors[key] = "a whole number";
    else if (v < min) errors[key] = `at least ${min}`;
    return v ?? NaN;
  };
  const amplitude = positive("excitation.amplitude", form.amplitude);
  const fMin = positive("excitation.f_min", form.fMin);
  const fMax = positive("excitation.f_max", form.fMax);
  const nyquist = rig.sampleRate / 2;
  if (!errors["excitation.f_max"] && fMax > nyquist) errors["excitation.f_max"] = `at most the Nyquist frequency ${fmtSI(nyquist, "Hz")}`;
  if (!errors["excitation.f_min"] && !errors["excitation.f_max"] && fMin >= fMax) errors["excitation.f_min"] = "must be below the highest frequency";
  const duration = positive("excitation.duration", form.duration);
  const periods = uses.periods ? count("excitation.periods", form.periods, form.kind === "multisine" ? 2 : 1) : DEFAULT_PERIODS;
  const points = uses.points ? count("excitation.points", form.points, 2) : DEFAULT_POINTS;
  const reported = uses.reported ? count("points", form.reported, 2) : DEFAULT_REPORTED;
  let modes: number | "auto" = "auto";
  if (form.modes !== "auto") {
    modes = count("fit.modes", form.modes, 1);
    if (!errors["fit.modes"] && modes > 8) errors["fit.modes"] = "at most 8";
  }
  const parameters = form.parameters.split(/[\s,]+/).filter(Boolean);
  if (parameters.some((name) => !/^[A-Za-z_]\w*$/.test(name))) errors["fit.parameters"] = "parameter names separated by commas";
  else if (new Set(parameters).size < parameters.length) errors["fit.parameters"] = "name each parameter once";
  if (Object.keys(errors).length) return { errors };
  return {
    body: {
      excitation: {
        kind: form.kind,
        injection: form.injection,
        amplitude: Number((amplitude / rig.amplitude.factor).toPrecision(12)),
        f_min: fMin,
        f_max: fMax,
        duration,
        periods,
        points,
      },
      fit: { modes, of: form.of === "" ? null : form.of, parameters },
      points: reported,
    },
  };
}
