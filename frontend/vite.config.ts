import { defineConfig } from "vitest/config";

// `npm run dev` proxies the API and the 3D view (HTTP and WebSockets) to a backend on STAGELAB_API
// (default http://127.0.0.1:8000); `npm run build` writes the panel into the backend package
// (backend/panel), which serves it at / and ships it in its wheel.
const target = process.env.STAGELAB_API ?? "http://127.0.0.1:8000";

export default defineConfig({
  base: "/",
  build: { outDir: "../backend/panel", emptyOutDir: true, target: "es2022", sourcemap: true, chunkSizeWarningLimit: 600 },
  worker: { format: "es" },
  server: {
    proxy: {
      "/api": { target, ws: true, changeOrigin: false },
      "/scene": { target, ws: true, changeOrigin: false },
    },
  },
  test: {
    environment: "happy-dom",
    include: ["tests/**/*.test.ts"],
    testTimeout: 20000,
  },
});
