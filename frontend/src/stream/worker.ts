// The stream worker: owns the WebSocket, decodes SLF1 frames off the main thread, reconnects with
// back-off, hands the page per-channel columns (transferred, not copied), and draws the scope's live
// traces on the page's OffscreenCanvases from a ring of its own, once per display frame.
/// <reference lib="webworker" />
import { SampleRing } from "../scope/ring";
import { type Ranges, TraceView } from "../scope/traces";
import { decodeFrame, FrameError, type HelloMessage, parseMessage } from "./decoder";
import type { FromWorker, LiveSpec, ToWorker } from "./protocol";

/** The longest live window the scope offers, s (the worker's ring holds a little more). */
const LONGEST_WINDOW = 5;

const scope = self as unknown as DedicatedWorkerGlobalScope;
let ws: WebSocket | null = null;
let url = "";
let wanted = false;
let attempt = 0;
let timer: ReturnType<typeof setTimeout> | null = null;

let ring: SampleRing | null = null;
let ringKey = "";
let sampleRate = 0;
const views = new Map<string, { canvas: OffscreenCanvas; view: TraceView }>();
let live: LiveSpec = { on: false, window: 0.5, cursors: [] };
let dirty = false;
let raf = 0;
let draws = 0;

const post = (m: FromWorker, transfer: Transferable[] = []) => scope.postMessage(m, transfer);

/** A hello: a ring for its channels and rate (kept across a reconnect to the same stream). */
function onHello(hello: HelloMessage): void {
  const key = JSON.stringify([hello.rig, hello.channels, hello.sample_rate, hello.decimation]);
  sampleRate = hello.sample_rate;
  if (key === ringKey && ring) return;
  ringKey = key;
  const rate = hello.sample_rate / Math.max(1, hello.decimation);
  ring = new SampleRing(Math.ceil(rate * LONGEST_WINDOW * 1.2) + hello.block_samples, hello.channels.length);
  for (const { view } of views.values()) view.ranges = {};
}

function schedule(): void {
  if (!raf && dirty && live.on && views.size) raf = scope.requestAnimationFrame(draw);
}

function draw(): void {
  raf = 0;
  if (!dirty || !live.on || !ring || !ring.length) return;
  dirty = false;
  const end = ring.newest();
  const span = Math.max(1, Math.round(live.window * sampleRate));
  const cursors = live.cursors.map((t) => t * sampleRate);
  let ranges: Record<string, Ranges> | undefined;
  let points = 0;
  for (const [id, { view }] of views) {
    const r = view.draw(ring, end, span, cursors);
    if (id === "pos" || !points) points = r.points;
    if (r.changed) (ranges ??= {})[id] = { ...view.ranges };
  }
  draws += 1;
  post({ type: "drawn", end, draws, points, ranges });
}

function open() {
  if (timer) clearTimeout(timer);
  timer = null;
  post({ type: "state", state: "connecting", attempt });
  const socket = new WebSocket(url);
  socket.binaryType = "arraybuffer";
  ws = socket;
  socket.onopen = () => {
    attempt = 0;
    post({ type: "state", state: "open" });
  };
  socket.onmessage = (e: MessageEvent) => {
    if (typeof e.data === "string") {
      const message = parseMessage(e.data);
      if (message?.type === "hello") onHello(message);
      if (message) post({ type: "message", message });
      return;
    }
    try {
      const { header, columns } = decodeFrame(e.data as ArrayBuffer);
      if (ring) {
        ring.push(header.first, header.decimation, columns, header.samples);
        dirty = true;
        schedule();
      }
      post({ type: "frame", header, columns }, columns.map((c) => c.buffer));
    } catch (err) {
      post({ type: "error", message: err instanceof FrameError ? err.message : String(err) });
    }
  };
  socket.onclose = (e: CloseEvent) => {
    if (ws !== socket) return;
    ws = null;
    if (!wanted) {
      post({ type: "state", state: "closed", reason: "closed" });
      return;
    }
    attempt += 1;
    const retryIn = Math.min(5000, 250 * 2 ** Math.min(attempt - 1, 5));
    post({ type: "state", state: "closed", reason: e.reason || `connection lost (code ${e.code})`, attempt, retryIn });
    timer = setTimeout(open, retryIn);
  };
}

scope.onmessage = (e: MessageEvent<ToWorker>) => {
  const m = e.data;
  if (m.type === "connect") {
    wanted = true;
    url = m.url;
    attempt = 0;
    const old = ws;
    ws = null;
    old?.close();
    open();
  } else if (m.type === "close") {
    wanted = false;
    if (timer) clearTimeout(timer);
    const old = ws;
    ws = null;
    old?.close();
    post({ type: "state", state: "closed", reason: "closed" });
  } else if (m.type === "send") {
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(m.text);
  } else if (m.type === "view") {
    const canvas = m.canvas ?? views.get(m.id)?.canvas;
    if (!canvas) return;
    canvas.width = m.spec.width;
    canvas.height = m.spec.height;
    const old = views.get(m.id);
    if (old && old.canvas === canvas) old.view.spec = m.spec;
    else views.set(m.id, { canvas, view: new TraceView(canvas.getContext("2d")!, m.spec) });
    dirty = true;
    schedule();
  } else if (m.type === "live") {
    live = m.live;
    dirty = true;
    schedule();
  }
};
