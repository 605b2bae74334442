// The page's side of the stream: starts the worker, (re)connects to a rig, dispatches hello, frames,
// events and connection state to listeners, and hands the worker the scope's live-trace canvases.
import type { ViewSpec } from "../scope/traces";
import type { EventMessage, FrameHeader, HelloMessage } from "./decoder";
import type { FromWorker, LiveSpec, ToWorker } from "./protocol";

export type DrawnMessage = Extract<FromWorker, { type: "drawn" }>;

export interface StreamListener {
  hello?(hello: HelloMessage): void;
  frame?(header: FrameHeader, columns: Float32Array[]): void;
  event?(event: EventMessage): void;
  state?(state: "connecting" | "open" | "closed", detail: { reason?: string; attempt?: number; retryIn?: number }): void;
  /** The worker drew the live traces. */
  drawn?(m: DrawnMessage): void;
}

export function streamUrl(rigId: string, location: Location = window.location): string {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}/api/rigs/${encodeURIComponent(rigId)}/stream`;
}

export class StreamConnection {
  private worker: Worker;
  private listeners = new Set<StreamListener>();
  state: "connecting" | "open" | "closed" = "closed";
  hello: HelloMessage | null = null;
  connects = 0;

  constructor() {
    this.worker = new Worker(new URL("./worker.ts", import.meta.url), { type: "module" });
    this.worker.onmessage = (e: MessageEvent<FromWorker>) => this.dispatch(e.data);
  }

  listen(l: StreamListener): () => void {
    this.listeners.add(l);
    return () => this.listeners.delete(l);
  }

  connect(rigId: string): void {
    this.hello = null;
    this.post({ type: "connect", url: streamUrl(rigId) });
  }

  close(): void {
    this.post({ type: "close" });
  }

  /** Give the worker a chart's trace canvas (once; it draws there from then on), or its new size. */
  view(id: string, spec: ViewSpec, canvas?: OffscreenCanvas): void {
    this.post({ type: "view", id, spec, canvas }, canvas ? [canvas] : []);
  }

  /** Start or stop the worker's live traces, with their window and cursors. */
  live(live: LiveSpec): void {
    this.post({ type: "live", live });
  }

  private post(m: ToWorker, transfer: Transferable[] = []): void {
    this.worker.postMessage(m, transfer);
  }

  private dispatch(m: FromWorker): void {
    if (m.type === "frame") {
      for (const l of this.listeners) l.frame?.(m.header, m.columns);
    } else if (m.type === "drawn") {
      for (const l of this.listeners) l.drawn?.(m);
    } else if (m.type === "message") {
      const msg = m.message;
      if (msg.type === "hello") {
        this.hello = msg;
        this.connects += 1;
        for (const l of this.listeners) l.hello?.(msg);
      } else if (msg.type === "event") {
        for (const l of this.listeners) l.event?.(msg);
      }
    } else if (m.type === "state") {
      this.state = m.state;
      for (const l of this.listeners) l.state?.(m.state, m);
    } else if (m.type === "error") {
      console.warn("stream:", m.message);
    }
  }
}
