// What the PSD view draws of a spectrum (GET /api/{captures|runs|identifications}/{id}/psd): the
// density on a log-log chart (f > 0 only; a density that is not > 0 has no place on a log axis), in the
// display unit of the channel's quantity squared per Hz (a length in the rig's finer unit: nm²/Hz).
import type { components } from "../api/schema";
import { finerUnit, fmtSI, lengthFactor, lengthLabel, unitLabel, type LengthUnit } from "../units";

type Spectrum = components["schemas"]["Spectrum"];
export type Part = Spectrum["part"];

/** The segments of a record a spectrum is taken of, in the operator's words. */
export const PARTS: { value: Part; label: string }[] = [
  { value: "before", label: "at rest (before the trigger)" },
  { value: "after", label: "from the trigger on" },
  { value: "all", label: "all samples" },
];

export interface PsdView {
  /** Hz, > 0, ascending. */
  frequency: number[];
  /** In ``unit``; null where the density is not > 0. */
  density: (number | null)[];
  /** The density's unit as shown: ``nm²/Hz``, ``V²/Hz``, ``1/Hz``. */
  unit: string;
  /** The channel's own unit as shown (``nm``, ``V``, "" dimensionless). */
  amplitudeUnit: string;
  /** One line: channel, segment, rms, resolution and samples. */
  summary: string;
}

/** The channel's unit from the service's ``<unit>^2/Hz``. */
export function channelUnit(densityUnit: string): string {
  const m = /^(.*)\^2\/Hz$/.exec(densityUnit);
  return m ? m[1] : densityUnit;
}

/** The view of ``s``; lengths are shown in the finer unit of the rig's display unit ``unit``. */
export function psdView(s: Spectrum, unit: LengthUnit): PsdView {
  const si = channelUnit(s.unit);
  const fine = finerUnit(unit);
  const length = si === "m";
  const factor = length ? lengthFactor(fine) ** 2 : 1;
  const amplitudeUnit = length ? lengthLabel(fine) : unitLabel(si);
  const frequency: number[] = [];
  const density: (number | null)[] = [];
  s.frequencies.forEach((f, i) => {
    if (!(Number.isFinite(f) && f > 0)) return;
    const p = s.psd[i];
    frequency.push(f);
    density.push(Number.isFinite(p) && p > 0 ? p * factor : null);
  });
  const part = PARTS.find((p) => p.value === s.part)?.label ?? s.part;
  return {
    frequency,
    density,
    unit: amplitudeUnit ? `${amplitudeUnit}²/Hz` : "1/Hz",
    amplitudeUnit,
    summary: `${s.channel}, ${part}: rms ${fmtSI(s.rms, si === "1" ? "" : si)} about the mean, ${s.samples.toLocaleString("en")} samples, resolution ${fmtSI(s.resolution, "Hz")}`,
  };
}
