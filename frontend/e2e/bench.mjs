// Benchmark (not a timed test): the front panel at the full stream rate in headless Chromium (software
// rendering). Per case: frames drawn per second, the main thread's busy share (Chrome's TaskDuration via
// CDP: scripts, layout, paint, canvas rasterisation), Chromium's CPU (all its processes, and the GPU
// process alone, from /proc), and the header's delay in showing TRIPPED / ARMED after an e-stop / arm.
//
//   npm run build && npm run bench                     the current build against the targets
//   BENCH_BASELINE=<git rev> npm run bench             also a build of <rev>, measured side by side
//   BENCH_SECONDS=10 BENCH_REPEAT=2                    window per case (s), rounds of all cases
//   BENCH_CASES=<regular expression>                   only the cases whose names match
//
// The baseline is built from `git archive <rev> frontend` into backend/panel/baseline/ (base /baseline/), which
// the backend serves beside the current build: same backend, same browser, cases interleaved.
import { execFileSync } from "node:child_process";
import { mkdtempSync, readdirSync, readFileSync, rmSync, symlinkSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { dist, frontend, openPanel, root, startStack, TOKEN, waitFor } from "./harness.mjs";

const SECONDS = Number(process.env.BENCH_SECONDS ?? 10);
const REPEAT = Number(process.env.BENCH_REPEAT ?? 2);
const BASELINE = process.env.BENCH_BASELINE ?? "";
const TARGET = { busy: 30, fps: 55, fpsAfterScene: 50, headerMs: 10 };

/** Build revision ``rev`` of the panel into backend/panel/baseline/, served at /baseline/. */
function buildBaseline(rev) {
  const tmp = mkdtempSync(join(tmpdir(), "stagelab-bench-baseline-"));
  try {
    const tar = execFileSync("git", ["-C", root, "archive", rev, "frontend"], { maxBuffer: 1 << 28 });
    execFileSync("tar", ["-x", "-C", tmp], { input: tar });
    symlinkSync(join(frontend, "node_modules"), join(tmp, "frontend", "node_modules"));
    execFileSync(join(frontend, "node_modules", ".bin", "vite"), ["build", "--base", "/baseline/", "--outDir", join(dist, "baseline"), "--emptyOutDir", "--logLevel", "warn"], {
      cwd: join(tmp, "frontend"),
      stdio: "inherit",
    });
  } finally {
    rmSync(tmp, { recursive: true, force: true });
  }
}

const TICK = 100; // USER_HZ
/** CPU seconds so far of this process's Chromium descendants: all of them, and the GPU process. */
function chromiumCpu() {
  const procs = new Map();
  for (const d of readdirSync("/proc")) {
    if (!/^\d+$/.test(d)) continue;
    try {
      const stat = readFileSync(`/proc/${d}/stat`, "utf8");
      const f = stat.slice(stat.lastIndexOf(")") + 2).split(" ");
      procs.set(Number(d), { ppid: Number(f[1]), cpu: (Number(f[11]) + Number(f[12])) / TICK, cmd: readFileSync(`/proc/${d}/cmdline`, "utf8") });
    } catch {
      /* the process ended */
    }
  }
  const mine = new Set([process.pid]);
  for (let grew = true; grew; ) {
    grew = false;
    for (const [pid, p] of procs) {
      if (mine.has(pid) || !mine.has(p.ppid)) continue;
      mine.add(pid);
      grew = true;
    }
  }
  let all = 0;
  let gpu = 0;
  for (const pid of mine) {
    const p = procs.get(pid);
    if (!p || !/chrom/i.test(p.cmd.split("\0")[0])) continue;
    all += p.cpu;
    if (p.cmd.includes("--type=gpu-process")) gpu += p.cpu;
  }
  return { all, gpu };
}

async function openBuild(stack, build, rig) {
  const { page } = await openPanel(stack, { login: true, rig });
  if (build.path !== "/") {
    await page.goto(`${stack.url}${build.path}#${rig}`);
    await page.waitForSelector("#logout");
  }
  await waitFor(() => page.evaluate(() => window.__stagelab.scope.stats.samplesReceived > 20_000), { what: "stream warm-up" });
  return page;
}

/** The 3D view's tab shown until viser's scene is live in it. */
async function openScene(page) {
  await page.click("#tab-scene", { timeout: 180_000 });
  await waitFor(async () => /solenoid-x: x = /.test((await page.frameLocator("#scene-frame").locator("body").textContent({ timeout: 5000 })) ?? ""), { timeout: 180_000, what: "viser's live text" });
}

/** ms from a command's response to the header's state chip matching ``re``, or the refusal. */
function headerDelay(page, rig, command, re) {
  return page.evaluate(
    async ([rig, command, source, token]) => {
      const re = new RegExp(source, "i");
      const chip = document.querySelector('[data-chip="state"]');
      const r = await fetch(`/api/rigs/${rig}/${command}`, { method: "POST", headers: { Authorization: `Bearer ${token}`, "Content-Type": "application/json" }, body: "{}" });
      const t0 = performance.now();
      if (!r.ok) return `refused (HTTP ${r.status})`;
      await new Promise((resolve) => {
        const check = () => (re.test(chip.textContent) ? resolve() : requestAnimationFrame(check));
        check();
      });
      return performance.now() - t0;
    },
    [rig, command, re.source, TOKEN],
  );
}

/** Median header delays of ``n`` e-stop / re-arm pairs (each from the other state), then disarmed. */
async function headerDelays(page, rig, n = 5) {
  const tripped = [];
  const armed = [];
  for (let i = 0; i < n; i++) {
    tripped.push(await headerDelay(page, rig, "estop", /TRIPPED|ESTOP/));
    await page.waitForTimeout(200);
    armed.push(await headerDelay(page, rig, "arm", /^ARMED/));
    await page.waitForTimeout(200);
  }
  await page.evaluate(async ([rig, token]) => fetch(`/api/rigs/${rig}/disarm`, { method: "POST", headers: { Authorization: `Bearer ${token}` } }), [rig, TOKEN]);
  const median = (v) => v.find((x) => typeof x === "string") ?? [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];
  return { header_tripped_ms: median(tripped), header_armed_ms: median(armed) };
}

async function measure(stack, build, c) {
  const page = await openBuild(stack, build, c.rig);
  await page.selectOption("#scope-window", String(c.window));
  if (c.scene !== "never") await openScene(page);
  if (c.scene === "left") {
    await page.click("#tab-captures", { timeout: 180_000 });
    await page.waitForTimeout(1000);
  }
  const cdp = await page.context().newCDPSession(page);
  await cdp.send("Performance.enable");
  const metrics = async () => Object.fromEntries((await cdp.send("Performance.getMetrics")).metrics.map((m) => [m.name, m.value]));
  const snap = () => page.evaluate(() => {
    const sc = window.__stagelab.scope;
    return { draws: sc.stats.draws, samples: sc.stats.samplesReceived, points: sc.stats.points ?? sc.posSeries?.length ?? 0 };
  });
  const m0 = await metrics();
  const c0 = chromiumCpu();
  const s0 = await snap();
  const t0 = Date.now();
  await new Promise((r) => setTimeout(r, SECONDS * 1000));
  const m1 = await metrics();
  const c1 = chromiumCpu();
  const s1 = await snap();
  const dt = (Date.now() - t0) / 1000;
  const r = {
    build: build.name,
    case: c.name,
    fps: (s1.draws - s0.draws) / dt,
    samples_per_s: (s1.samples - s0.samples) / dt,
    points_per_series: s1.points,
    main_thread_busy_percent: ((m1.TaskDuration - m0.TaskDuration) / dt) * 100,
    main_thread_ms_per_frame: ((m1.TaskDuration - m0.TaskDuration) * 1000) / Math.max(1, s1.draws - s0.draws),
    script_percent: ((m1.ScriptDuration - m0.ScriptDuration) / dt) * 100,
    chromium_cpu_percent: ((c1.all - c0.all) / dt) * 100,
    gpu_process_cpu_percent: ((c1.gpu - c0.gpu) / dt) * 100,
  };
  if (c.header) Object.assign(r, await headerDelays(page, c.rig));
  await page.close();
  return r;
}

const ALL_CASES = [
  { name: "solenoid 0.5 s", rig: "solenoid-x", window: 0.5, scene: "never" },
  { name: "solenoid 2 s", rig: "solenoid-x", window: 2, scene: "never" },
  { name: "piezo 0.05 s", rig: "piezo-x", window: 0.05, scene: "never" },
  { name: "solenoid 0.5 s, 3D view open", rig: "solenoid-x", window: 0.5, scene: "open", header: true },
  { name: "solenoid 0.5 s, 3D view left", rig: "solenoid-x", window: 0.5, scene: "left", header: true },
];

const CASES = ALL_CASES.filter((c) => new RegExp(process.env.BENCH_CASES ?? "").test(c.name));

const f1 = (v) => (v === undefined ? "" : typeof v === "string" ? v : v.toFixed(1));
function print(rows) {
  const head = ["case", "build", "fps", "main busy %", "ms/frame", "script %", "Chromium CPU %", "GPU proc %", "TRIPPED ms", "ARMED ms", "points"];
  const lines = rows.map((r) => [r.case, r.build, f1(r.fps), f1(r.main_thread_busy_percent), r.main_thread_ms_per_frame.toFixed(2), f1(r.script_percent), f1(r.chromium_cpu_percent), f1(r.gpu_process_cpu_percent), f1(r.header_tripped_ms), f1(r.header_armed_ms), String(r.points_per_series)]);
  const w = head.map((h, i) => Math.max(h.length, ...lines.map((l) => l[i].length)));
  for (const l of [head, ...lines]) console.log(l.map((c, i) => (i < 2 ? c.padEnd(w[i]) : c.padStart(w[i]))).join("  "));
}

if (BASELINE) buildBaseline(BASELINE);
const builds = [...(BASELINE ? [{ name: `old ${BASELINE}`, path: "/baseline/" }] : []), { name: "new", path: "/" }];
const stack = await startStack();
const results = [];
const failed = [];
try {
  for (let round = 1; round <= REPEAT; round++) {
    for (const c of CASES) {
      for (const build of round % 2 ? builds : [...builds].reverse()) {
        try {
          const r = { round, ...(await measure(stack, build, c)) };
          results.push(r);
          console.error(`round ${round}: ${r.case}, ${r.build}: ${f1(r.fps)} fps, main thread ${f1(r.main_thread_busy_percent)} % busy`);
        } catch (e) {
          // a loaded machine can starve a page past Playwright's timeouts: report the case, go on
          failed.push({ round, case: c.name, build: build.name, error: String(e).split("\n")[0] });
          console.error(`round ${round}: ${c.name}, ${build.name}: not measured: ${failed.at(-1).error}`);
          for (const p of stack.context.pages()) await p.close().catch(() => {});
        }
      }
    }
  }
  console.log(`\n${SECONDS} s per case, ${REPEAT} rounds, load ${readFileSync("/proc/loadavg", "utf8").split(" ").slice(0, 3).join(" ")}`);
  print(results);
  console.log("\nTargets (new build):");
  for (const round of new Set(results.map((r) => r.round))) {
    const mine = results.filter((r) => r.round === round && r.build === "new");
    const old = results.filter((r) => r.round === round && r.build !== "new");
    for (const r of mine) {
      const o = old.find((x) => x.case === r.case);
      const ratio = o ? `; old/new main-thread busy ${(o.main_thread_busy_percent / r.main_thread_busy_percent).toFixed(1)}x, fps new/old ${(r.fps / o.fps).toFixed(2)}x` : "";
      const busy = r.main_thread_busy_percent <= TARGET.busy && r.fps >= TARGET.fps;
      const verdict = r.case.endsWith("3D view open") ? "no target while the view is shown" : `target <= ${TARGET.busy} % at >= ${TARGET.fps} fps: ${busy ? "PASS" : "FAIL"}`;
      const header = r.header_tripped_ms === undefined ? "" : `; header TRIPPED ${f1(r.header_tripped_ms)} ms, ARMED ${f1(r.header_armed_ms)} ms (target <= ${TARGET.headerMs} ms: ${r.header_tripped_ms <= TARGET.headerMs && r.header_armed_ms <= TARGET.headerMs ? "PASS" : "FAIL"})`;
      console.log(`round ${round} ${r.case}: busy ${f1(r.main_thread_busy_percent)} % at ${f1(r.fps)} fps (${verdict})${ratio}${header}`);
    }
    const never = mine.find((r) => r.case === "solenoid 0.5 s");
    const left = mine.find((r) => r.case.endsWith("3D view left"));
    if (never && left) {
      console.log(`round ${round} 3D view left vs never opened: ${f1(left.fps)} vs ${f1(never.fps)} fps (target >= ${TARGET.fpsAfterScene}: ${left.fps >= TARGET.fpsAfterScene ? "PASS" : "FAIL"}), GPU process ${f1(left.gpu_process_cpu_percent)} vs ${f1(never.gpu_process_cpu_percent)} % CPU, Chromium ${f1(left.chromium_cpu_percent)} vs ${f1(never.chromium_cpu_percent)} %`);
    }
  }
  for (const f of failed) console.log(`not measured: round ${f.round} ${f.case}, ${f.build}: ${f.error}`);
  console.log(JSON.stringify({ seconds: SECONDS, repeat: REPEAT, baseline: BASELINE || null, results, failed }, null, 2));
} finally {
  await stack.close();
  if (BASELINE) rmSync(join(dist, "baseline"), { recursive: true, force: true });
}
