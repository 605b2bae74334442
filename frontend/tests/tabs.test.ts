import { describe, expect, it } from "vitest";
import { tabs } from "../src/tabs";

describe("tabs", () => {
  it("tells a panel when its tab is shown and when it is left, once each", () => {
    const panels = [document.createElement("section"), document.createElement("section"), document.createElement("section")];
    const seen: string[] = [];
    panels.forEach((p, i) => {
      p.addEventListener("tab-shown", () => seen.push(`shown ${i}`));
      p.addEventListener("tab-hidden", () => seen.push(`hidden ${i}`));
    });
    const root = tabs("Tools", panels.map((panel, i) => ({ id: `t${i}`, title: `T${i}`, panel })));
    document.body.append(root);
    expect(seen).toEqual(["shown 0"]);
    const [, b1, b2] = root.querySelectorAll<HTMLButtonElement>("[role=tab]");
    b2.click();
    b2.click(); // already shown: no event
    b1.click();
    expect(seen).toEqual(["shown 0", "hidden 0", "shown 2", "hidden 2", "shown 1"]);
    expect(panels.map((p) => p.parentElement!.hidden)).toEqual([true, false, true]);
    root.remove();
  });
});
