// "Use this model" for the reference model: the dominant mode of an identification's fitted plant as the
// reference model's (3.41) omega_m (rad/s) and zeta_m, for a controller that has those parameters.
import type { components } from "../api/schema";
import type { JsonSchema } from "../api/types";

type Result = components["schemas"]["IdentifyResult"];

export interface DominantMode {
  /** rad/s */
  omega_n: number;
  zeta: number;
  /** The mode's static gain, the unit of the fitted response. */
  gain: number;
}

/** The under-damped second-order mode (0 <= zeta < 1) of largest |static gain| in the fit, or null. */
export function dominantMode(result: Result): DominantMode | null {
  let best: DominantMode | null = null;
  for (const m of result.fit.modes) {
    if (m.omega_n === null || m.zeta === null || !(m.omega_n > 0) || !(m.zeta >= 0 && m.zeta < 1)) continue;
    const gain = m.gain ?? 0;
    if (!best || Math.abs(gain) > Math.abs(best.gain)) best = { omega_n: m.omega_n, zeta: m.zeta, gain };
  }
  return best;
}

export type ReferenceProposal = { params: { omega_m: number; zeta_m: number }; mode: DominantMode; why?: undefined } | { why: string; params?: undefined };

/**
 * The reference-model parameters from ``result`` for controller ``name`` (parameter ``schema``), or why
 * there are none: the controller has no omega_m and zeta_m, the fit is not of the plant (the reference
 * model is the plant's own mode; a closed loop's mode is the controller's doing), or no mode was fitted.
 */
export function referenceProposal(result: Result, name: string, schema: JsonSchema | undefined): ReferenceProposal {
  const props = schema?.properties ?? {};
  if (!("omega_m" in props && "zeta_m" in props)) return { why: `the controller ${name} has no reference-model mode to set (omega_m, zeta_m)` };
  if (result.fit.of !== "plant") return { why: "this fit is of the closed loop T, whose modes are the controller's doing; the reference model (3.41) is the plant's own mode: identify at the plant input, or fit the plant P" };
  const mode = dominantMode(result);
  if (!mode) return { why: "the fit has no under-damped second-order mode (0 ≤ ζ < 1)" };
  return { params: { omega_m: Number(mode.omega_n.toPrecision(5)), zeta_m: Number(mode.zeta.toPrecision(4)) }, mode };
}
