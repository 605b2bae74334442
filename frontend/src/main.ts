// The front panel: wires the API, the stream worker, the scope and the panels together.
import "uplot/dist/uPlot.min.css";
import "./style.css";
import { Api } from "./api/client";
import { Context } from "./context";
import { h } from "./dom";
import { CapturePanel } from "./panels/captures";
import { CommandPanel } from "./panels/command";
import { ControllerPanel } from "./panels/controller";
import { DisturbancePanel } from "./panels/disturb";
import { ExperimentPanel } from "./panels/experiments";
import { Header } from "./panels/header";
import { IdentifyPanel } from "./panels/identify";
import { RecorderPanel } from "./panels/recorder";
import { ScenePanel } from "./panels/scene";
import { ShaperPanel } from "./panels/shaper";
import { SweepPanel } from "./panels/sweeps";
import { LiveScope } from "./scope/live";
import { StreamConnection } from "./stream/connection";
import { tabs } from "./tabs";
import type { Catalog } from "./api/types";

const api = new Api();
const ctx = new Context(api);
const stream = new StreamConnection();
const scope = new LiveScope(stream);

function selectRig(id: string): void {
  const s = ctx.rigs.find((r) => r.id === id);
  if (!s) return;
  ctx.status = s;
  if (location.hash !== `#${id}`) history.replaceState(null, "", `#${id}`);
  ctx.emit("rig", s);
  ctx.emit("status", s);
  stream.connect(id);
  void ctx.refreshStatus();
}

const header = new Header(ctx, stream, scope, selectRig);
const command = new CommandPanel(ctx);
const controller = new ControllerPanel(ctx);
const captures = new CapturePanel(ctx);
const shaper = new ShaperPanel(ctx, captures);
const disturb = new DisturbancePanel(ctx);
const experiments = new ExperimentPanel(ctx);
const scene = new ScenePanel(ctx);
const recorder = new RecorderPanel(ctx);
const sweeps = new SweepPanel(ctx);
// a shaper designed from an identification goes to the Shaper tab, to be previewed and applied there
// reference-model parameters from one go into the controller's form, pending until applied there
const identify = new IdentifyPanel(
  ctx,
  (design, id) => {
    shaper.adopt(design, id);
    document.getElementById("tab-shaper")?.click();
  },
  (params, id, mode) => controller.propose(params, id, mode),
);

stream.listen({
  hello: (hello) => {
    if (hello.rig === ctx.rigId) scope.configure(hello, ctx.unit);
  },
  frame: (header, columns) => scope.push(header, columns),
  event: (e) => {
    ctx.emit("event", e);
    if (e.event !== "capture" && e.event !== "identification_progress") void ctx.refreshStatus();
  },
});

const app = document.getElementById("app")!;
app.replaceChildren(
  header.element,
  h(
    "main",
    { class: "layout" },
    h("div", { class: "main-col" }, scope.element, tabs("Tools", [
      { id: "captures", title: "Captures", panel: captures.element },
      { id: "shaper", title: "Shaper", panel: shaper.element },
      { id: "experiments", title: "Experiments", panel: experiments.element },
      { id: "identify", title: "Identify", panel: identify.element },
      { id: "recorder", title: "Recorder", panel: recorder.element },
      { id: "sweeps", title: "Sweeps", panel: sweeps.element },
      { id: "disturbances", title: "Disturbances & faults", panel: disturb.element },
      { id: "scene", title: "3D view", panel: scene.element },
    ])),
    h("div", { class: "side-col" }, command.element, controller.element),
  ),
);

async function boot(): Promise<void> {
  try {
    const [session, catalog, rigs] = await Promise.all([
      api.call("get", "/api/session"),
      api.call("get", "/api/catalog"),
      api.call("get", "/api/rigs"),
    ]);
    ctx.role = session.role;
    ctx.catalog = catalog as Catalog; // its parameter schemas read as JSON Schema documents
    ctx.rigs = rigs;
  } catch (e) {
    app.prepend(h("div", { class: "banner error", role: "alert" }, `The service does not answer: ${(e as Error).message}. Retrying…`));
    setTimeout(() => location.reload(), 3000);
    return;
  }
  ctx.emit("role", ctx.role);
  const wanted = decodeURIComponent(location.hash.slice(1));
  const first = ctx.rigs.find((r) => r.id === wanted) ?? ctx.rigs[0];
  header.setRigs(ctx.rigs, first?.id ?? "");
  if (first) selectRig(first.id);
  setInterval(() => void ctx.refreshStatus(), 1000);
}

// for the end-to-end tests and the benchmark: read-only handles on the live objects
(window as unknown as { __stagelab: unknown }).__stagelab = { ctx, scope, stream, captures, identify, experiments, controller };
void boot();
