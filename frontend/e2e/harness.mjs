// End-to-end harness: a real backend (`stagelab serve` on a free loopback port, temp data dir, a token)
// serving the built panel (backend/panel) at /, and headless Debian Chromium.
import { spawn } from "node:child_process";
import { existsSync, mkdtempSync, rmSync } from "node:fs";
import net from "node:net";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
export const frontend = resolve(here, "..");
export const root = resolve(frontend, "..");
/** Where `npm run build` writes the panel: inside the backend package, which serves it at /. */
export const dist = join(root, "backend", "panel");
export const TOKEN = "e2e-operator-token";
const STAGELAB = process.env.STAGELAB_BIN ?? join(root, ".venv", "bin", "stagelab");
const CHROMIUM = process.env.CHROMIUM ?? "/usr/bin/chromium";

/** Poll ``fn`` until it returns a truthy value (no fixed sleeps: a condition with a generous deadline). */
export async function waitFor(fn, { timeout = 60_000, interval = 100, what = "condition" } = {}) {
  const end = Date.now() + timeout;
  let last;
  while (Date.now() < end) {
    try {
      const v = await fn();
      if (v) return v;
    } catch (e) {
      last = e;
    }
    await new Promise((r) => setTimeout(r, interval));
  }
  throw new Error(`timed out after ${timeout} ms waiting for ${what}${last ? `: ${last.message}` : ""}`);
}

export function freePort() {
  return new Promise((res, rej) => {
    const s = net.createServer();
    s.unref();
    s.on("error", rej);
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => res(port));
    });
  });
}

async function getJson(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return r.json();
}

/** Start `stagelab serve` (``env``: more of its settings, e.g. STAGELAB_CONFIG); resolves when /api/health
 * says the service is ready: every rig's loop runs paced and answers (a command sent before that, while a
 * loop still compiles its kernel, may wait past its deadline and be cancelled). */
export async function startBackend({ port, dataDir, env: extra = {} }) {
  const env = {
    ...process.env,
    ...extra,
    STAGELAB_TOKEN: TOKEN,
    STAGELAB_DATA_DIR: dataDir,
    STAGELAB_ALLOWED_ORIGINS: JSON.stringify([`http://127.0.0.1:${port}`, `http://localhost:${port}`]),
  };
  const proc = spawn(STAGELAB, ["serve", "--port", String(port), "--host", "127.0.0.1"], { env, cwd: root, stdio: ["ignore", "pipe", "pipe"] });
  let log = "";
  proc.stdout.on("data", (d) => (log += d));
  proc.stderr.on("data", (d) => (log += d));
  const exited = new Promise((r) => proc.on("exit", (code) => r(code)));
  const url = `http://127.0.0.1:${port}`;
  await waitFor(
    async () => {
      if (proc.exitCode !== null) throw new Error(`stagelab serve exited with ${proc.exitCode}: ${log.slice(-2000)}`);
      const h = await getJson(`${url}/api/health`);
      return h.ready;
    },
    { timeout: 120_000, interval: 250, what: "the backend's /api/health" },
  );
  return {
    url,
    port,
    proc,
    log: () => log,
    async stop() {
      if (proc.exitCode === null) {
        proc.kill("SIGTERM");
        const t = setTimeout(() => proc.kill("SIGKILL"), 15_000);
        await exited;
        clearTimeout(t);
      }
    },
  };
}

/** Whether the backend serves the built panel at /. */
async function backendServesPanel(url) {
  try {
    const r = await fetch(`${url}/`);
    return r.ok && (await r.text()).includes("stagelab front panel");
  } catch {
    return false;
  }
}

/** The whole rig: backend (``env``: more of its settings), panel URL, and a fresh headless Chromium. */
export async function startStack({ env = {} } = {}) {
  if (!existsSync(join(dist, "index.html"))) throw new Error("backend/panel is missing: run `npm run build` first");
  if (!existsSync(CHROMIUM)) throw new Error(`no Chromium at ${CHROMIUM}: apt-get update && apt-get install -y chromium (or set CHROMIUM)`);
  if (!existsSync(STAGELAB)) throw new Error(`no ${STAGELAB}: run \`make install\` at the top level first (or set STAGELAB_BIN)`);
  const dataDir = mkdtempSync(join(tmpdir(), "stagelab-e2e-data-"));
  const backendPort = await freePort();
  let backend = await startBackend({ port: backendPort, dataDir, env });
  if (!(await backendServesPanel(backend.url))) {
    await backend.stop();
    throw new Error(`the backend does not serve the panel at ${backend.url}/`);
  }
  const profile = mkdtempSync(join(tmpdir(), "stagelab-e2e-chromium-"));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"],
    viewport: { width: 1600, height: 1000 },
    acceptDownloads: true,
  });
  context.setDefaultTimeout(60_000);
  return {
    url: backend.url,
    get backend() {
      return backend;
    },
    context,
    dataDir,
    async restartBackend() {
      await backend.stop();
      backend = await startBackend({ port: backendPort, dataDir, env });
    },
    async close() {
      await context.close().catch(() => {});
      await backend.stop();
      rmSync(profile, { recursive: true, force: true });
      rmSync(dataDir, { recursive: true, force: true });
    },
  };
}

/** A fresh page on the panel, console errors collected. */
export async function openPanel(stack, { login = false, rig } = {}) {
  const page = await stack.context.newPage();
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  // the browser logs every 4xx response as a console error; the panel shows those refusals itself
  page.on("console", (m) => m.type() === "error" && !/Failed to load resource: .* status of 4\d\d/.test(m.text()) && errors.push(m.text()));
  await page.goto(`${stack.url}/${rig ? `#${rig}` : ""}`);
  await page.waitForSelector("#rig-select option", { state: "attached" });
  await page.waitForSelector("#logout, #token");
  if (login && (await page.locator("#token").count())) {
    await page.fill("#token", TOKEN);
    await page.click("#login");
  }
  if (login) await page.waitForSelector("#logout");
  else if (await page.locator("#logout").count()) {
    await page.click("#logout");
    await page.waitForSelector("#token");
  }
  return { page, errors };
}

/** Samples the scope has received so far. */
export const scopeSamples = (page) => page.evaluate(() => window.__stagelab.scope.stats.samplesReceived);
export const scopeDraws = (page) => page.evaluate(() => window.__stagelab.scope.stats.draws);
