import { describe, expect, it } from "vitest";
import { channelUnit, levelScale, levelToSI, recordingBody, triggerBody, type TriggerForm } from "../src/recorder/trigger";

const form: TriggerForm = { channel: "error", level: "0.1", edge: "rising", pre: "5", post: "20", mode: "single", holdoff: "0", autoTimeout: "500" };

describe("the recorder's trigger and recording requests", () => {
  it("gives each channel its unit: m for positions and errors, the plant input's for control_*", () => {
    for (const c of ["position", "command", "model_position", "error"]) expect(channelUnit(c, ["u"], ["V"])).toBe("m");
    expect(channelUnit("control_u", ["u"], ["V"])).toBe("V");
    expect(channelUnit("control_i", ["u", "i"], ["V", "A"])).toBe("A");
    expect(channelUnit("control_w", ["u"], ["V"])).toBe("");
    expect(channelUnit("other", ["u"], ["V"])).toBe("");
  });

  it("converts a level typed in the display unit to SI; other units as they are", () => {
    expect(levelScale("m", "um")).toEqual({ factor: 1e6, label: "µm" });
    expect(levelScale("V", "um")).toEqual({ factor: 1, label: "V" });
    expect(levelToSI("0.1", "m", "um")).toBeCloseTo(1e-7, 20);
    expect(levelToSI("2.5", "m", "mm")).toBeCloseTo(2.5e-3, 18);
    expect(levelToSI("1.5", "V", "nm")).toBe(1.5);
    expect(levelToSI("abc", "m", "um")).toBeNull();
  });

  it("builds the trigger in SI (times typed in ms) or names the fields that are not numbers", () => {
    expect(triggerBody(form, "m", "um")).toEqual({
      body: { channel: "error", level: expect.closeTo(1e-7, 20), edge: "rising", pre: 0.005, post: 0.02, mode: "single", holdoff: 0, auto_timeout: 0.5 },
    });
    expect(triggerBody({ ...form, level: "", post: "x" }, "m", "um")).toEqual({ errors: { level: "give a number", post: "give a number of ms" } });
  });

  it("records every channel by default (null), or the chosen ones; refuses none and a bad duration", () => {
    const all = ["position", "command", "error"];
    expect(recordingBody(["error", "position", "command"], all, "60")).toEqual({ body: { channels: null, max_duration: 60 } });
    expect(recordingBody(["error"], all, "1.5")).toEqual({ body: { channels: ["error"], max_duration: 1.5 } });
    expect(recordingBody([], all, "0")).toEqual({ errors: { channels: "choose at least one channel", max_duration: "give a duration in s above 0" } });
  });
});
