// End-to-end: the 3D view tab embeds the backend's viser scene (through its /scene/ proxy) and it draws
// live; with the view switched off on the service, the tab says so.
import assert from "node:assert/strict";
import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import { TOKEN, freePort, openPanel, root, startBackend, startStack, waitFor } from "./harness.mjs";

const shots = join(root, "docs", "screenshots");
mkdirSync(shots, { recursive: true });

describe("3D view in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("the tab embeds the viser scene, live, with the rig's exaggeration beside it", async () => {
    const { page, errors } = await openPanel(stack, { rig: "piezo-x" });
    assert.equal(await page.locator("#scene-frame").count(), 0, "the view loads only once its tab is shown");
    await page.click("#tab-scene");
    const frame = page.frameLocator("#scene-frame");
    await waitFor(async () => /piezo-x: displacement along x drawn ×2,?000/.test(await page.textContent("#scene-factor")), { what: "the factor beside the view" });
    assert.equal(await page.getAttribute("#scene-frame", "src"), "/scene/");
    // viser's client runs in the frame, its canvas sized, and its WebSocket (through the proxy) brought the
    // scene's read-only text: every rig with its position and factor
    await frame.locator("canvas").first().waitFor({ state: "visible" });
    const box = await frame.locator("canvas").first().boundingBox();
    assert.ok(box.width > 300 && box.height > 300, `canvas ${box.width} x ${box.height}`);
    await waitFor(async () => /piezo-x: x = [+-]\d+\.\d+ µm \(drawn ×2000\)/.test(await frame.locator("body").textContent()), { what: "viser's live text" });
    assert.match(await frame.locator("body").textContent(), /solenoid-x: x = -0\.6\d\d mm \(drawn ×10\)/);
    // the piezo moved to 4 µm: the view follows (8 mm in the scene)
    const command = (path, body) =>
      page.evaluate(
        async ([path, body, token]) => (await fetch(path, { method: "POST", headers: { Authorization: `Bearer ${token}`, "Content-Type": "application/json" }, body: JSON.stringify(body) })).status,
        [path, body, TOKEN],
      );
    assert.equal(await command("/api/rigs/piezo-x/arm", {}), 200);
    assert.equal(await command("/api/rigs/piezo-x/setpoint", { position: 4e-6 }), 200);
    await waitFor(async () => /piezo-x: x = \+(3\.9[5-9]|4\.0[0-5])\d µm/.test(await frame.locator("body").textContent()), { what: "the piezo at 4 µm in the view" });
    await page.locator("#scene-frame").scrollIntoViewIfNeeded();
    const notices = frame.locator(".mantine-Notification-closeButton"); // e.g. "Software WebGL rendering detected"
    for (let n = await notices.count(); n > 0; n--) await notices.first().click();
    await page.waitForTimeout(1500); // let the software WebGL renderer draw a few frames for the picture
    await page.locator("section[aria-labelledby=scene-title]").screenshot({ path: join(shots, "scene.png") });
    assert.deepEqual(errors.filter((e) => !/WebGL|GPU/i.test(e)), []);
    assert.equal(await command("/api/rigs/piezo-x/setpoint", { position: 0 }), 200);
    assert.equal(await command("/api/rigs/piezo-x/disarm", {}), 200);
    await page.close();
  });

  test("the view's page may connect to its own origin only", async () => {
    // viser's client connects to whatever server a ?websocket= URL parameter names; the page's
    // Content-Security-Policy refuses every origin but its own (here: the same backend under another
    // host name, which the browser treats as another site)
    const page = await stack.context.newPage();
    await page.goto(`${stack.url}/scene/`);
    const seen = await page.evaluate(
      ([own, other]) =>
        new Promise((resolve) => {
          const events = new Set();
          const note = (e) => {
            events.add(e);
            if (events.has("own open") && events.has("other refused")) resolve([...events].sort());
          };
          document.addEventListener("securitypolicyviolation", (e) => e.violatedDirective === "connect-src" && e.blockedURI === other && note("other refused"));
          const foreign = new WebSocket(other);
          foreign.onopen = () => note("other open");
          const own_ = new WebSocket(own);
          own_.onopen = () => note("own open");
          setTimeout(() => resolve([...events, "timed out"].sort()), 30_000);
        }),
      [stack.url.replace("http://", "ws://") + "/scene", stack.url.replace("http://127.0.0.1", "ws://localhost") + "/scene"],
    );
    assert.deepEqual(seen, ["other refused", "own open"]);
    await page.close();
  });

  test("with the view switched off, the tab says so", async () => {
    const dataDir = mkdtempSync(join(tmpdir(), "stagelab-e2e-noscene-"));
    process.env.STAGELAB_SCENE = "false";
    const backend = await startBackend({ port: await freePort(), dataDir }).finally(() => delete process.env.STAGELAB_SCENE);
    try {
      const page = await stack.context.newPage();
      await page.goto(`${backend.url}/`);
      await page.click("#tab-scene");
      await page.waitForSelector("#scene-disabled");
      assert.match(await page.textContent("#scene-disabled"), /3D view is switched off.*STAGELAB_SCENE/);
      assert.equal(await page.locator("#scene-frame").count(), 0);
      await page.close();
    } finally {
      await backend.stop();
      rmSync(dataDir, { recursive: true, force: true });
    }
  });
});
