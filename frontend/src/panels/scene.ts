// The 3D view: the backend's viser scene of the stages, embedded from /scene/ (same origin, read-only),
// with the chosen rig's exaggeration factor beside it, or why there is no view. The view (WebGL and its
// own WebSocket, on the page's main thread) exists only while its tab is shown: leaving the tab removes
// the frame, so a hidden view costs nothing; coming back loads it again.
import type { components } from "../api/schema";
import type { Context } from "../context";
import { h } from "../dom";

type SceneStatus = components["schemas"]["SceneStatus"];

export class ScenePanel {
  readonly element: HTMLElement;
  private body: HTMLElement;
  private factor: HTMLElement;
  private scene: SceneStatus | null = null;
  private shown = false;

  constructor(private ctx: Context) {
    this.factor = h("p", { id: "scene-factor", class: "muted", "aria-live": "polite" });
    this.body = h("div", { class: "scene-body" }, h("p", { class: "muted" }, "Loading the 3D view…"));
    this.element = h(
      "section",
      { class: "panel", "aria-labelledby": "scene-title" },
      h("h2", { id: "scene-title" }, "3D view of the stages"),
      this.factor,
      this.body,
    );
    ctx.on("rig", () => this.showFactor());
    this.element.addEventListener("tab-shown", () => {
      this.shown = true;
      void this.load();
    });
    this.element.addEventListener("tab-hidden", () => {
      this.shown = false;
      if (this.scene?.enabled) this.body.replaceChildren(h("p", { id: "scene-paused", class: "muted" }, "The 3D view is stopped while its tab is hidden."));
    });
  }

  /** Ask the backend (once) whether the view runs; embed it or say why not. */
  private async load(): Promise<void> {
    if (!this.scene) {
      try {
        this.scene = await this.ctx.api.call("get", "/api/scene");
      } catch (e) {
        this.body.replaceChildren(h("p", { class: "banner error", role: "alert" }, `The 3D view is unavailable: ${(e as Error).message}`));
        return;
      }
    }
    if (!this.shown) return; // the tab was left while the status was on its way
    if (!this.scene.enabled) {
      this.body.replaceChildren(
        h("p", { id: "scene-disabled", class: "banner", role: "status" }, "The 3D view is switched off on this service (setting STAGELAB_SCENE)."),
      );
    } else if (!this.body.querySelector("#scene-frame")) {
      const frame = h("iframe", { id: "scene-frame", src: this.scene.path, title: "3D view of the stages (read-only, live)" });
      frame.style.cssText = "width: 100%; height: 520px; border: 0; display: block";
      this.body.replaceChildren(frame);
    }
    this.showFactor();
  }

  private showFactor(): void {
    const rig = this.ctx.rigId;
    const drawn = rig ? this.scene?.rigs[rig] : undefined;
    this.factor.textContent = drawn
      ? `${rig}: displacement along ${drawn.axis} drawn ×${drawn.exaggeration.toLocaleString()} (every rig's factor is written in the scene). Read-only: drag to turn the view.`
      : "";
  }
}
