import { describe, expect, it } from "vitest";
import { SampleRing } from "../src/scope/ring";
import { holdRange, type TraceContext, TraceView } from "../src/scope/traces";

/** A drawing context that records the polyline vertices of each stroke. */
function recorder() {
  const strokes: [number, number][][] = [];
  const fills: [number, number, number, number][][] = [];
  let path: [number, number][] = [];
  let rects: [number, number, number, number][] = [];
  const texts: string[] = [];
  const ctx: TraceContext = {
    strokeStyle: "",
    fillStyle: "",
    lineWidth: 1,
    font: "",
    clearRect: () => {},
    beginPath: () => {
      path = [];
      rects = [];
    },
    rect: (x: number, y: number, w: number, h: number) => rects.push([x, y, w, h]),
    fill: () => fills.push(rects),
    moveTo: (x: number, y: number) => path.push([x, y]),
    lineTo: (x: number, y: number) => path.push([x, y]),
    stroke: () => strokes.push(path),
    setLineDash: () => {},
    fillText: (t: string) => texts.push(t),
    save: () => {},
    restore: () => {},
  } as unknown as TraceContext;
  return { ctx, strokes, fills, texts };
}

const ringOf = (n: number, f: (i: number) => number) => {
  const r = new SampleRing(n, 1);
  r.push(0, 1, [Float32Array.from({ length: n }, (_, i) => f(i))]);
  return r;
};

describe("holdRange", () => {
  it("keeps the range while the data stays inside and fills a third of it", () => {
    const r = holdRange(undefined, 0, 1);
    expect(r[0]).toBeLessThan(0);
    expect(r[1]).toBeGreaterThan(1);
    expect(holdRange(r, 0.1, 0.9)).toBe(r);
    expect(holdRange(r, 0, 1.2)).not.toBe(r); // left the range
    expect(holdRange(r, 0.4, 0.5)).not.toBe(r); // shrank to a tenth
  });

  it("holds a flat trace's range instead of recomputing it every frame", () => {
    const r = holdRange(undefined, 0, 0);
    expect(holdRange(r, 0, 0)).toBe(r);
    const s = holdRange(undefined, -0.65, -0.65);
    expect(holdRange(s, -0.65, -0.65)).toBe(s);
  });
});

describe("TraceView", () => {
  it("draws dense data as one bar per pixel column, continuous, and keeps a one-sample spike", () => {
    const ring = ringOf(100_000, (i) => (i === 54_321 ? 5 : Math.sin(i / 1000)));
    const { ctx, fills } = recorder();
    const view = new TraceView(ctx, { width: 500, height: 200, dpr: 1, series: [{ channel: 0, factor: 1, scale: "y", color: "#000", width: 1 }] });
    const r = view.draw(ring, 99_999, 100_000, []);
    expect(r.changed).toBe(true);
    const bars = fills[0];
    expect(bars.length).toBe(501); // columns 0..500: the newest sample sits on the right edge
    expect(bars.map((b) => b[0])).toEqual(Array.from({ length: 501 }, (_, i) => i));
    // pixel-aligned, at least one pixel tall, each touching the previous one (a continuous trace)
    for (const [, y, w, h] of bars) expect([Number.isInteger(y), w, h >= 1]).toEqual([true, 1, true]);
    for (let i = 1; i < bars.length; i++) {
      const [, y1, , h1] = bars[i - 1];
      const [, y2, , h2] = bars[i];
      expect(y2 <= y1 + h1 && y1 <= y2 + h2).toBe(true);
    }
    // the spike (the data's maximum) reaches the top of its column, inside the canvas
    const [lo, hi] = view.ranges.y!;
    const ySpike = 200 - ((5 - lo) / (hi - lo)) * 200;
    expect(Math.min(...bars.map((b) => b[1]))).toBe(Math.floor(ySpike));
    expect(ySpike).toBeGreaterThan(0);
    // the same data again: the ranges hold, the page need not redraw its axes
    expect(view.draw(ring, 99_999, 100_000, []).changed).toBe(false);
  });

  it("dashes a dense trace as columns on and off", () => {
    const ring = ringOf(10_000, (i) => i);
    const { ctx, fills } = recorder();
    const view = new TraceView(ctx, { width: 90, height: 100, dpr: 1, series: [{ channel: 0, factor: 1, scale: "y", color: "#000", width: 1, dash: [6, 3] }] });
    view.draw(ring, 9999, 10_000, []);
    const xs = fills[0].map((b) => b[0]);
    expect(xs.slice(0, 8)).toEqual([0, 1, 2, 3, 4, 5, 9, 10]);
    expect(xs.every((x) => x % 9 < 6)).toBe(true);
  });

  it("draws sparse samples at their own times, lifts the pen over non-finite ones, and marks the cursors", () => {
    const ring = ringOf(10, (i) => (i === 5 ? NaN : i));
    const { ctx, strokes, texts } = recorder();
    const view = new TraceView(ctx, { width: 1000, height: 100, dpr: 1, series: [{ channel: 0, factor: 2, scale: "y", color: "#000", width: 1 }] });
    view.draw(ring, 9, 10, [2, 7]);
    const xs = strokes[0].map((p) => p[0]);
    expect(xs).toEqual([100, 200, 300, 400, 500, 700, 800, 900, 1000]);
    expect(strokes.length).toBe(3); // the trace, then cursors A and B
    expect(strokes[1][0][0]).toBe(300);
    expect(texts).toEqual(["A", "B"]);
    expect(view.ranges.y![1]).toBeGreaterThan(18); // factor 2: the largest value 9 is drawn as 18
  });
});
