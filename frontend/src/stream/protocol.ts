// Messages between the page and the stream worker.
import type { Ranges, ViewSpec } from "../scope/traces";
import type { FrameHeader, StreamMessage } from "./decoder";

/** What the worker's live traces show: on or off, the window in seconds, cursors A/B in seconds. */
export interface LiveSpec {
  on: boolean;
  window: number;
  cursors: number[];
}

export type ToWorker =
  | { type: "connect"; url: string }
  | { type: "close" }
  | { type: "send"; text: string }
  /** A chart's live traces: its OffscreenCanvas once (transferred), then only size and series. */
  | { type: "view"; id: string; canvas?: OffscreenCanvas; spec: ViewSpec }
  | { type: "live"; live: LiveSpec };

export type FromWorker =
  | { type: "state"; state: "connecting" | "open" | "closed"; reason?: string; attempt?: number; retryIn?: number }
  | { type: "frame"; header: FrameHeader; columns: Float32Array[] }
  | { type: "message"; message: StreamMessage }
  | { type: "error"; message: string }
  /** The live traces were drawn up to sample ``end``: draws so far, points per series, and y ranges that changed (by view). */
  | { type: "drawn"; end: number; draws: number; points: number; ranges?: Record<string, Ranges> };
