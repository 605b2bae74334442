// An identification job in the operator's words: why it cannot start now, how far it got, how it ended.
import type { components } from "../api/schema";
import { holdText, type Context, type Hold } from "../context";
import { latched } from "../panels/header";
import type { RigStatus } from "../api/types";
import { fmt, fmtSI, fmtTime, humanise } from "../units";

type Identification = components["schemas"]["IdentificationOut"];
type Progress = components["schemas"]["IdentificationProgress"];

const PHASES: Record<string, string> = {
  starting: "starting",
  exciting: "exciting",
  estimating: "estimating the responses",
  done: "done",
};

/** Why Start is disabled now (null: it is not). */
export function startBlocked(s: RigStatus | null, operator: boolean, hold: Hold | null): string | null {
  if (!operator) return "Read-only view: log in with the operator token to identify.";
  if (!s) return "No rig chosen.";
  if (hold?.job === "identification") return `${holdText(hold).name} runs on this rig: wait for it, or cancel it.`;
  if (hold) return `${holdText(hold).name} runs on this rig: identify when it has ended.`;
  const latch = latched(s);
  if (latch) return `${latch}. Re-arm the rig first (Set point panel): the excitation plays on the armed loop.`;
  if (!s.armed) return "The rig is disarmed: arm it first (Set point panel). The excitation moves the stage about its set point, loop closed.";
  return null;
}

/** ``Identification #3: exciting — 12,000 of 40,000 samples (30 %)``. */
export function progressText(id: number, status: string, p: Pick<Progress, "fraction" | "played" | "total" | "phase"> & { cancelling?: boolean }): string {
  const what = status === "running" ? (p.cancelling ? "cancelling" : PHASES[p.phase] ?? p.phase) : status;
  return `Identification #${id}: ${what} — ${p.played.toLocaleString("en")} of ${p.total.toLocaleString("en")} samples (${fmt(p.fraction * 100, 3)} %)`;
}

const FIT_OF: Record<string, string> = { plant: "plant P", closed_loop: "closed loop T" };

/** How ``d`` ended, and whether that is good news: a trip or a cancel keeps what was measured. */
export function outcomeText(d: Identification): { text: string; kind: "ok" | "error" } {
  const played = d.progress.played;
  const rate = d.sample_rate ?? null;
  const ran = rate ? ` (${fmtTime(played / rate)} at ${fmtSI(rate, "Hz")})` : "";
  const fit = d.result?.fit;
  const fitted = fit ? `fit of the ${FIT_OF[fit.of] ?? fit.of}: ${fit.modes.length} mode${fit.modes.length === 1 ? "" : "s"}, misfit ${fmt((fit.error ?? NaN) * 100, 3)} %` : "";
  // "cancelled by x" after "cancelled" reads "cancelled by x"
  const why = !d.message ? "" : d.message.startsWith(`${d.status} `) ? d.message.slice(d.status.length) : `: ${humanise(d.message)}`;
  if (d.status === "completed") return { kind: "ok", text: `Identification #${d.id} completed: ${played.toLocaleString("en")} samples${ran}; ${fitted}.` };
  if (d.status === "tripped" || d.status === "cancelled") {
    const kept = d.result
      ? `What was measured is kept: the responses below are estimated from the ${played.toLocaleString("en")} samples that ran${ran}${fitted ? `; ${fitted}` : ""}.`
      : `What was measured is kept (${played.toLocaleString("en")} samples${rate ? ` over ${fmtTime(played / rate)}` : ""}) and can be downloaded below, but too little ran to estimate the responses.`;
    return { kind: "error", text: `Identification #${d.id} ${d.status}${why}. ${kept}` };
  }
  return { kind: "error", text: `Identification #${d.id} ${d.status}${why}.` };
}

/** An excitation's kind in words (``stepped_sine`` is "stepped sine"). */
export const kindText = (kind: unknown) => String(kind ?? "").replace(/_/g, " ");

/** One line of the history list: ``#3 multisine at the set point — completed — <date>``. */
export function historyLabel(d: Identification): string {
  const e = (d.spec as { excitation?: { kind?: string; injection?: string } }).excitation;
  const where = e?.injection === "plant_input" ? "at the plant input" : "at the set point";
  return `#${d.id} ${kindText(e?.kind)} ${where} — ${d.status} — ${new Date(d.created).toLocaleString()}`;
}

/** The current rig's latest identifications, newest first; null when the request failed or the rig was
 * switched before the answer came (the answer is then not this rig's). */
export async function rigIdentifications(ctx: Context): Promise<Identification[] | null> {
  const rig = ctx.rigId;
  if (!rig) return null;
  try {
    const list = await ctx.api.call("get", "/api/identifications", { query: { rig, limit: 50 } });
    return rig === ctx.rigId ? list : null;
  } catch {
    return null;
  }
}
