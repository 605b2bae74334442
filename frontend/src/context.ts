// What every panel shares: the API, who we are, the chosen rig's status and the catalog, and a small
// event bus so panels react to each other without knowing each other.
import { Api, ApiError } from "./api/client";
import type { EventMessage } from "./stream/decoder";
import type { CaptureSummary, Catalog, CatalogController, RigStatus } from "./api/types";
import { humanise, type LengthUnit } from "./units";

export type Role = "operator" | "anonymous";

/** A job that holds the chosen rig (the service refuses other commands, naming it): manual motion and the
 * controller are locked while it runs. */
export interface Hold {
  job: "experiment" | "identification";
  id: number;
}

/** A hold in words, and the tab it is cancelled from: ``Identification #3`` and ``Identify``. */
export function holdText(hold: Hold): { name: string; tab: string } {
  return hold.job === "experiment" ? { name: `Experiment #${hold.id}`, tab: "Experiments" } : { name: `Identification #${hold.id}`, tab: "Identify" };
}

interface Events {
  status: RigStatus;
  rig: RigStatus;
  role: Role;
  event: EventMessage;
  capture: CaptureSummary;
  /** The job holding the chosen rig, or null. */
  hold: Hold | null;
  /** The sampled-data check of the active design (null: it has no linear model). */
  stability: { stable: boolean | null; text: string };
}

export class Context {
  role: Role = "anonymous";
  status: RigStatus | null = null;
  catalog: Catalog | null = null;
  rigs: RigStatus[] = [];
  /** The job holding the chosen rig, or null. */
  hold: Hold | null = null;
  private handlers = new Map<keyof Events, ((v: never) => void)[]>();
  private refreshing: Promise<void> | null = null;
  private queued: Promise<void> | null = null;

  constructor(readonly api: Api) {}

  on<K extends keyof Events>(name: K, fn: (v: Events[K]) => void): void {
    const list = this.handlers.get(name) ?? [];
    list.push(fn as (v: never) => void);
    this.handlers.set(name, list);
  }

  emit<K extends keyof Events>(name: K, value: Events[K]): void {
    for (const fn of this.handlers.get(name) ?? []) {
      try {
        (fn as (v: Events[K]) => void)(value);
      } catch (e) {
        console.error(`handler of ${name} failed`, e);
      }
    }
  }

  get rigId(): string | null {
    return this.status?.id ?? null;
  }

  get unit(): LengthUnit {
    return (this.status?.display_unit ?? "mm") as LengthUnit;
  }

  get isOperator(): boolean {
    return this.role === "operator";
  }

  controllerInfo(name: string): CatalogController | undefined {
    const plant = this.status ? this.catalog?.plants[this.status.plant] : undefined;
    return plant?.controllers[name];
  }

  /**
   * Fetch the chosen rig's status and tell the panels. Calls while a fetch is in flight share one
   * follow-up fetch started after it, so a caller always sees a status from after its call.
   */
  refreshStatus(): Promise<void> {
    if (!this.refreshing) {
      this.refreshing = this.fetchStatus().finally(() => (this.refreshing = null));
      return this.refreshing;
    }
    if (!this.queued) {
      this.queued = this.refreshing.then(() => {
        this.queued = null;
        return this.refreshStatus();
      });
    }
    return this.queued;
  }

  private async fetchStatus(): Promise<void> {
    const id = this.rigId;
    if (!id) return;
    try {
      const s = await this.api.call("get", "/api/rigs/{rig_id}", { path: { rig_id: id } });
      if (s.id === this.rigId) {
        this.status = s;
        this.emit("status", s);
      }
    } catch (e) {
      if (!(e instanceof ApiError)) throw e;
    }
  }
}

/** Say that a job holds the chosen rig (or none does). */
export function setHold(ctx: Context, hold: Hold | null): void {
  if (ctx.hold?.job === hold?.job && ctx.hold?.id === hold?.id) return;
  ctx.hold = hold;
  ctx.emit("hold", hold);
}

/** Run an operator action: show what happened in ``out``; returns the result or null on refusal. */
export async function act<T>(out: HTMLElement, what: string, call: () => Promise<T>): Promise<T | null> {
  out.dataset.kind = "info";
  out.textContent = `${what}…`;
  try {
    const r = await call();
    const sample = (r as { sample?: number } | null)?.sample;
    out.dataset.kind = "ok";
    out.textContent = sample !== undefined ? `${what}: done at sample ${sample.toLocaleString()}` : `${what}: done`;
    return r;
  } catch (e) {
    out.dataset.kind = "error";
    out.textContent = `${what} refused: ${humanise(e instanceof Error ? e.message : String(e))}`;
    return null;
  }
}
