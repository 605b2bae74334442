import { describe, expect, it } from "vitest";
import { decodeFrame, decodeHeader, encodeFrame, FrameError, HEADER_SIZE, parseMessage } from "../src/stream/decoder";
import { hasPython, py } from "./python";

describe("SLF1 decoder", () => {
  it("round-trips header fields and per-channel columns", () => {
    const rows = [
      [1, 2, 3],
      [4, 5, 6],
    ];
    const buf = encodeFrame(rows, { first: 2 ** 40 + 7, sampleRate: 10_000, decimation: 5, armed: true, dropped: 3 });
    expect(buf.byteLength).toBe(HEADER_SIZE + 2 * 3 * 4);
    const { header, columns } = decodeFrame(buf);
    expect(header).toMatchObject({ version: 1, armed: true, tripped: false, channels: 3, samples: 2, decimation: 5, dropped: 3, first: 2 ** 40 + 7, sampleRate: 10_000, headerSize: 40 });
    expect(Array.from(columns[0])).toEqual([1, 4]);
    expect(Array.from(columns[2])).toEqual([3, 6]);
  });

  it("decodes an empty frame", () => {
    const { header, columns } = decodeFrame(encodeFrame([], { first: 0, sampleRate: 1 }));
    expect(header.samples).toBe(0);
    expect(columns).toEqual([]);
  });

  it("refuses bad magic, short buffers and wrong sizes", () => {
    const good = encodeFrame([[1]], { first: 0, sampleRate: 1 });
    const bad = good.slice(0);
    new Uint8Array(bad)[0] = 0x58;
    expect(() => decodeHeader(bad)).toThrow(FrameError);
    expect(() => decodeHeader(good.slice(0, 20))).toThrow(/at least 40 bytes/);
    expect(() => decodeHeader(good.slice(0, good.byteLength - 1))).toThrow(/needs 44 bytes/);
  });

  it("skips to header_size when a later version has a longer header", () => {
    const base = new Uint8Array(encodeFrame([[7, 8]], { first: 1, sampleRate: 2 }));
    const longer = new Uint8Array(base.length + 8);
    longer.set(base.subarray(0, 40));
    longer.set(base.subarray(40), 48);
    new DataView(longer.buffer).setUint16(10, 48, true);
    new DataView(longer.buffer).setUint16(4, 2, true);
    const { header, columns } = decodeFrame(longer.buffer);
    expect(header.version).toBe(2);
    expect(Array.from(columns[1])).toEqual([8]);
  });

  it.skipIf(!hasPython)("decodes the bytes of the backend's reference encoder", () => {
    const hex = py(`
import numpy as np
from backend.stream import encode_frame
data = np.array([[0.001, -2.5e-6, 3.0], [np.nan, 1e-9, -4.0]])
print(encode_frame(data, first=123456789, sample_rate=10000.0, decimation=2, armed=True, tripped=True, dropped=9).hex())
`).trim();
    const bytes = new Uint8Array(hex.match(/../g)!.map((b) => parseInt(b, 16)));
    const { header, columns } = decodeFrame(bytes.buffer);
    expect(header).toMatchObject({ first: 123456789, sampleRate: 10000, decimation: 2, armed: true, tripped: true, dropped: 9, channels: 3, samples: 2 });
    expect(columns[0][0]).toBeCloseTo(0.001, 9);
    expect(columns[0][1]).toBe(0); // NaN goes out as 0
    expect(columns[1][0]).toBeCloseTo(-2.5e-6, 12);
    expect(columns[2][1]).toBe(-4);
  }, 120_000); // the backend's import takes a minute on a loaded machine

  it("parses JSON messages and ignores others", () => {
    expect(parseMessage('{"type":"hello","rig":"x","channels":[]}')?.type).toBe("hello");
    expect(parseMessage('{"type":"event","event":"capture","sample":3}')?.type).toBe("event");
    expect(parseMessage("not json")).toBeNull();
    expect(parseMessage('{"type":"other"}')).toBeNull();
  });
});
