// happy-dom has no 2D canvas: imported for its effect, it gives the charts a context and paths whose
// methods do nothing.
const inert = () =>
  new Proxy({} as Record<string | symbol, unknown>, {
    get: (t, k) => (k in t ? t[k] : () => ({ width: 0 })),
    set: (t, k, v) => ((t[k] = v), true),
  });
HTMLCanvasElement.prototype.getContext = inert as never;
(globalThis as Record<string, unknown>).Path2D = function Path2D() {
  return inert();
};
