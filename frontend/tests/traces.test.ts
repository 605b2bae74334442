import { describe, expect, it } from "vitest";
import { SampleRing } from "../src/scope/ring";
import { holdRange, type TraceContext, TraceView } from "../src/scope/traces";

/** A drawing context that records the polyline vertices of each stroke. */
function recorder() {
  const strokes: [number, number][][] = [];
  let path: [number, number][] = [];
  const texts: string[] = [];
  const ctx: TraceContext = {
    strokeStyle: "",
    fillStyle: "",
    lineWidth: 1,
    font: "",
    clearRect: () => {},
    beginPath: () => (path = []),
    moveTo: (x: number, y: number) => path.push([x, y]),
    lineTo: (x: number, y: number) => path.push([x, y]),
    stroke: () => strokes.push(path),
    setLineDash: () => {},
    fillText: (t: string) => texts.push(t),
    save: () => {},
    restore: () => {},
  } as unknown as TraceContext;
  return { ctx, strokes, texts };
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
  it("draws at most four vertices per pixel column and keeps a one-sample spike", () => {
    const ring = ringOf(100_000, (i) => (i === 54_321 ? 5 : Math.sin(i / 1000)));
    const { ctx, strokes } = recorder();
    const view = new TraceView(ctx, { width: 500, height: 200, dpr: 1, series: [{ channel: 0, factor: 1, scale: "y", color: "#000", width: 1 }] });
    const r = view.draw(ring, 99_999, 100_000, []);
    expect(r.changed).toBe(true);
    const pts = strokes[0];
    expect(pts.length).toBeLessThanOrEqual(4 * 501); // columns 0..500: the newest sample sits on the right edge
    expect(pts.length).toBeGreaterThan(500);
    // y in pixels: the spike (the data's maximum) is the topmost vertex, inside the canvas
    const [lo, hi] = view.ranges.y!;
    const ySpike = 200 - ((5 - lo) / (hi - lo)) * 200;
    expect(Math.min(...pts.map((p) => p[1]))).toBeCloseTo(ySpike, 6);
    expect(ySpike).toBeGreaterThan(0);
    for (let i = 1; i < pts.length; i++) expect(pts[i][0]).toBeGreaterThanOrEqual(pts[i - 1][0]);
    // the same data again: the ranges hold, the page need not redraw its axes
    expect(view.draw(ring, 99_999, 100_000, []).changed).toBe(false);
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
