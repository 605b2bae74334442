// The SLF1 binary frame (docs/stream.md, backend/stream.py): a 40-byte little-endian header, then
// samples x channels float32, row by row. Readers skip to header_size and accept any version.

import type { EventMessage, HelloMessage, ReplyMessage, StreamMessage } from "../api/types";

export const MAGIC = "SLF1";
export const HEADER_SIZE = 40;
export const FLAG_ARMED = 1;
export const FLAG_TRIPPED = 2;

export interface FrameHeader {
  version: number;
  armed: boolean;
  tripped: boolean;
  channels: number;
  headerSize: number;
  samples: number;
  decimation: number;
  /** Frames dropped for this client so far (cumulative). */
  dropped: number;
  /** Absolute index of the first sample since the rig started. */
  first: number;
  /** The rig's full sample rate, Hz. */
  sampleRate: number;
}

export interface DecodedFrame {
  header: FrameHeader;
  /** One array per channel (float32, SI units), in the order of the hello's channels. */
  columns: Float32Array[];
}

export class FrameError extends Error {}

export function decodeHeader(buffer: ArrayBuffer): FrameHeader {
  if (buffer.byteLength < HEADER_SIZE) throw new FrameError(`a frame has at least ${HEADER_SIZE} bytes, got ${buffer.byteLength}`);
  const v = new DataView(buffer);
  const magic = String.fromCharCode(v.getUint8(0), v.getUint8(1), v.getUint8(2), v.getUint8(3));
  if (magic !== MAGIC) throw new FrameError(`bad magic ${JSON.stringify(magic)}, expected ${MAGIC}`);
  const flags = v.getUint16(6, true);
  const headerSize = v.getUint16(10, true);
  if (headerSize < HEADER_SIZE) throw new FrameError(`header_size ${headerSize} is below ${HEADER_SIZE}`);
  const header: FrameHeader = {
    version: v.getUint16(4, true),
    armed: (flags & FLAG_ARMED) !== 0,
    tripped: (flags & FLAG_TRIPPED) !== 0,
    channels: v.getUint16(8, true),
    headerSize,
    samples: v.getUint32(12, true),
    decimation: v.getUint32(16, true),
    dropped: v.getUint32(20, true),
    first: Number(v.getBigUint64(24, true)),
    sampleRate: v.getFloat64(32, true),
  };
  const expected = headerSize + 4 * header.samples * header.channels;
  if (buffer.byteLength !== expected) {
    throw new FrameError(`frame of ${header.samples} x ${header.channels} samples needs ${expected} bytes, got ${buffer.byteLength}`);
  }
  return header;
}

const littleEndian = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

/** Header and per-channel columns of an SLF1 frame. */
export function decodeFrame(buffer: ArrayBuffer): DecodedFrame {
  const header = decodeHeader(buffer);
  const { samples: n, channels: c, headerSize } = header;
  const columns = Array.from({ length: c }, () => new Float32Array(n));
  if (littleEndian && headerSize % 4 === 0) {
    const rows = new Float32Array(buffer, headerSize, n * c);
    for (let i = 0, k = 0; i < n; i++) for (let j = 0; j < c; j++, k++) columns[j][i] = rows[k];
  } else {
    const v = new DataView(buffer, headerSize);
    for (let i = 0, k = 0; i < n; i++) for (let j = 0; j < c; j++, k += 4) columns[j][i] = v.getFloat32(k, true);
  }
  return { header, columns };
}

/** An SLF1 frame (for tests and the benchmark's synthetic source); rows x channels in ``rows``. */
export function encodeFrame(
  rows: ArrayLike<number>[],
  opts: { first: number; sampleRate: number; decimation?: number; armed?: boolean; tripped?: boolean; dropped?: number },
): ArrayBuffer {
  const n = rows.length;
  const c = n ? rows[0].length : 0;
  const buffer = new ArrayBuffer(HEADER_SIZE + 4 * n * c);
  const v = new DataView(buffer);
  "SLF1".split("").forEach((ch, i) => v.setUint8(i, ch.charCodeAt(0)));
  v.setUint16(4, 1, true);
  v.setUint16(6, (opts.armed ? FLAG_ARMED : 0) | (opts.tripped ? FLAG_TRIPPED : 0), true);
  v.setUint16(8, c, true);
  v.setUint16(10, HEADER_SIZE, true);
  v.setUint32(12, n, true);
  v.setUint32(16, opts.decimation ?? 1, true);
  v.setUint32(20, opts.dropped ?? 0, true);
  v.setBigUint64(24, BigInt(opts.first), true);
  v.setFloat64(32, opts.sampleRate, true);
  for (let i = 0, k = HEADER_SIZE; i < n; i++) for (let j = 0; j < c; j++, k += 4) v.setFloat32(k, rows[i][j], true);
  return buffer;
}

// ---- JSON messages --------------------------------------------------------------------------------

// Their types are generated from the backend's models (src/api/types.ts).
export type { EventMessage, HelloMessage, ReplyMessage, StreamMessage };

export function parseMessage(text: string): StreamMessage | null {
  try {
    const m = JSON.parse(text) as { type?: string };
    if (m && (m.type === "hello" || m.type === "event" || m.type === "reply")) return m as StreamMessage;
  } catch {
    /* not JSON: ignored */
  }
  return null;
}
