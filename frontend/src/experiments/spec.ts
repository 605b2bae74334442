// An experiment of one controller or several in turn: the request's controllers, the POST's refusals
// sorted to the controller they name, and the summary table grouped by controller label.
import type { components } from "../api/schema";
import { fmt, lengthFactor, lengthLabel, type LengthUnit } from "../units";

type SpecController = components["schemas"]["ExperimentController"];
type Row = components["schemas"]["ExperimentDetail"]["table"][number];
type CurrentRun = components["schemas"]["CurrentRun"];

/** One controller of the builder: its catalog name, its parameters (SI) and its table label ("" = none). */
export interface ControllerEntry {
  name: string;
  params: Record<string, unknown>;
  label: string;
}

/** The table label a controller gets: its label, or its name. */
export function labelOf(e: ControllerEntry): string {
  return e.label.trim() || e.name;
}

/** The request's controller part: ``controller`` for one, ``controllers`` for several, in order. */
export function controllersPart(entries: ControllerEntry[]): { controller: SpecController } | { controllers: SpecController[] } {
  const out = entries.map((e) => ({ name: e.name, params: e.params, label: e.label.trim() || null }));
  return out.length === 1 ? { controller: out[0] } : { controllers: out };
}

/** Entries whose table label another entry before them already has: index -> message. */
export function duplicateLabels(entries: ControllerEntry[]): Map<number, string> {
  const seen = new Set<string>();
  const out = new Map<number, string>();
  entries.forEach((e, i) => {
    const l = labelOf(e);
    if (seen.has(l)) out.set(i, `label: “${l}” is taken by another controller: give this one its own label`);
    seen.add(l);
  });
  return out;
}

/**
 * A refusal's fields (``controllers.1.params.k``, ``controller.name``, ``setpoints``) split into those of
 * each controller entry (keyed by the rest: ``params.k``, ``name``, or "" for the controller as a whole)
 * and the others.
 */
export function splitErrors(fields: Record<string, string>): { entries: Map<number, Record<string, string>>; other: Record<string, string> } {
  const entries = new Map<number, Record<string, string>>();
  const other: Record<string, string> = {};
  for (const [key, msg] of Object.entries(fields)) {
    const m = /^controllers\.(\d+)(?:\.(.*))?$/.exec(key) ?? /^controller()(?:\.(.*))?$/.exec(key);
    if (!m) {
      other[key] = msg;
      continue;
    }
    const i = m[1] === "" ? 0 : Number(m[1]);
    entries.set(i, { ...(entries.get(i) ?? {}), [m[2] ?? ""]: msg });
  }
  return { entries, other };
}

/** The summary table's rows grouped by controller label, in the order the controllers ran. */
export function groupRows(rows: Row[]): { controller: string; rows: Row[] }[] {
  const groups: { controller: string; rows: Row[] }[] = [];
  for (const r of rows) {
    const g = groups.find((x) => x.controller === r.controller);
    if (g) g.rows.push(r);
    else groups.push({ controller: r.controller, rows: [r] });
  }
  return groups;
}

/** The controllers' labels of a stored experiment's spec (one or several). */
export function specLabels(spec: Record<string, unknown>): string[] {
  const one = spec.controller as SpecController | null | undefined;
  const list = (spec.controllers as SpecController[] | null | undefined) ?? (one ? [one] : []);
  return list.map((c) => c.label || c.name);
}

/** The controller label of run ``index`` of a stored experiment's spec: each controller's set points x
 * repeats run together, in turn (backend.experiments.plan). */
export function runLabel(spec: Record<string, unknown>, index: number): string {
  const per = ((spec.setpoints as unknown[] | undefined)?.length ?? 1) * Number(spec.repeats ?? 1);
  return specLabels(spec)[Math.floor(index / Math.max(1, per))] ?? "";
}

/** The run under way in words: which of ``total``, which controller, which set point (in ``unit``), its phase. */
export function runPhase(c: CurrentRun | null | undefined, total: number, unit: LengthUnit): string {
  return c ? `run ${c.index + 1} of ${total} (${c.controller}, set point ${fmt(c.setpoint * lengthFactor(unit))} ${lengthLabel(unit)}): ${c.phase}` : "";
}
