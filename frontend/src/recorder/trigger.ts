// The recorder's pure parts: a channel's unit, the trigger level between the display unit and SI, and
// the trigger's and the recording's request bodies (SI inside: m, s; the plant input's unit).
import type { components } from "../api/schema";
import { parseNumber } from "../form/schema-form";
import { lengthFactor, lengthLabel, unitLabel, type LengthUnit } from "../units";

type TriggerConfig = components["schemas"]["TriggerConfig"];
type RecordingSpec = components["schemas"]["RecordingSpec"];

const LENGTH_CHANNELS = new Set(["position", "command", "model_position", "error"]);

/** The SI unit of a rig channel: m for positions and errors, the plant input's unit for ``control_<input>``
 * ("" when unknown), as the service's channel_units. */
export function channelUnit(channel: string, inputs: string[], inputUnits: string[]): string {
  if (LENGTH_CHANNELS.has(channel)) return "m";
  const i = inputs.indexOf(channel.replace(/^control_/, ""));
  return channel.startsWith("control_") && i >= 0 ? inputUnits[i] : "";
}

/** How a channel's values are shown: lengths in the display unit, others in their own SI unit. */
export function levelScale(unit: string, display: LengthUnit): { factor: number; label: string } {
  return unit === "m" ? { factor: lengthFactor(display), label: lengthLabel(display) } : { factor: 1, label: unitLabel(unit) };
}

/** A level typed in the shown unit as SI (null: not a number). */
export function levelToSI(text: string, unit: string, display: LengthUnit): number | null {
  const v = parseNumber(text);
  return v === null ? null : v / levelScale(unit, display).factor;
}

/** What the trigger form holds, as typed (times in ms). */
export interface TriggerForm {
  channel: string;
  level: string;
  edge: string;
  pre: string;
  post: string;
  mode: string;
  holdoff: string;
  autoTimeout: string;
}

/** The trigger's request body in SI, or the fields that are not numbers (by API field name). */
export function triggerBody(f: TriggerForm, unit: string, display: LengthUnit): { body: TriggerConfig } | { errors: Record<string, string> } {
  const errors: Record<string, string> = {};
  const level = levelToSI(f.level, unit, display);
  if (level === null) errors.level = "give a number";
  const ms = (name: string, text: string) => {
    const v = parseNumber(text);
    if (v === null) errors[name] = "give a number of ms";
    return v === null ? 0 : v / 1e3;
  };
  const body = {
    channel: f.channel,
    level: level ?? 0,
    edge: f.edge as TriggerConfig["edge"],
    pre: ms("pre", f.pre),
    post: ms("post", f.post),
    mode: f.mode as TriggerConfig["mode"],
    holdoff: ms("holdoff", f.holdoff),
    auto_timeout: ms("auto_timeout", f.autoTimeout),
  };
  return Object.keys(errors).length ? { errors } : { body };
}

/** The recording's request body: the chosen channels (all of them: null, the service's default) and the
 * longest duration in s. */
export function recordingBody(chosen: string[], all: string[], maxDuration: string): { body: Pick<RecordingSpec, "channels" | "max_duration"> } | { errors: Record<string, string> } {
  const d = parseNumber(maxDuration);
  const errors: Record<string, string> = {};
  if (d === null || d <= 0) errors.max_duration = "give a duration in s above 0";
  if (!chosen.length) errors.channels = "choose at least one channel";
  if (Object.keys(errors).length) return { errors };
  const every = all.length === chosen.length && all.every((c) => chosen.includes(c));
  return { body: { channels: every ? null : chosen, max_duration: d! } };
}
