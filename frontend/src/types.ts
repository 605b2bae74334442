// Shapes of the JSON the backend returns as free-form dicts (its routes declare dict[str, Any], so the
// generated OpenAPI types cannot describe them yet). Field names and SI units follow backend/rigs/rig.py.

export interface LoopStats {
  blocks: number;
  overruns: number;
  lateness_p99: number;
  lateness_max: number;
  compute_p99: number;
  cpu_share: number;
}

export interface ControllerState {
  name: string;
  params: Record<string, unknown>;
}

export interface RigStatus {
  id: string;
  title: string;
  plant: string;
  simulated: boolean;
  sample_rate: number;
  block_samples: number;
  time_scale: number;
  armed: boolean;
  tripped: boolean;
  trip: { reason: string; sample: number; time: number; cause?: string } | null;
  controller: ControllerState;
  previous_params: Record<string, unknown> | null;
  /** Steps of the parameter history: how many undos and redos are available. */
  param_history?: { undo: number; redo: number };
  setpoint: number;
  position: number | null;
  samples: number;
  time: number;
  outputs: (number | null)[];
  inputs: string[];
  input_units: string[];
  channels: string[];
  travel: [number, number];
  display_unit: "m" | "mm" | "um" | "nm";
  faults: string[];
  plant_params: Record<string, unknown>;
  noise_std: number;
  loop: LoopStats;
  controllers: string[];
  /** Not in the backend yet: stream drop counters if it adds them. */
  stream?: { dropped?: number; clients?: number };
}

export interface JsonSchema {
  type?: string | string[];
  title?: string;
  description?: string;
  default?: unknown;
  unit?: string;
  minimum?: number;
  maximum?: number;
  exclusiveMinimum?: number;
  exclusiveMaximum?: number;
  minItems?: number;
  maxItems?: number;
  minLength?: number;
  maxLength?: number;
  enum?: unknown[];
  anyOf?: JsonSchema[];
  items?: JsonSchema;
  properties?: Record<string, JsonSchema>;
  required?: string[];
  additionalProperties?: boolean | JsonSchema;
  $ref?: string;
  $defs?: Record<string, JsonSchema>;
}

export interface CatalogController {
  title: string;
  equations: string;
  schema: JsonSchema;
  defaults: Record<string, unknown>;
}

export interface Catalog {
  plants: Record<
    string,
    { schema: JsonSchema; defaults: Record<string, unknown>; controllers: Record<string, CatalogController> }
  >;
  shapers: Record<string, string>;
}

export interface StepMetricsJson {
  overshoot_percent: number | null;
  settling_time: number | null;
  steady_state_error: number | null;
  rmse: number | null;
  peak_time?: number | null;
  final_value?: number | null;
  rise_time?: number | null;
}

export interface CaptureSummary {
  id: number;
  rig: string;
  trigger: number;
  start: number;
  t_trigger: number;
  pre_trigger: number;
  samples: number;
  setpoint: number;
  initial: number;
  metrics: StepMetricsJson;
  controller: ControllerState;
  /** Did the model error y_m - y leave the predicted envelope (m, s after the trigger)? null: no envelope. */
  envelope: EnvelopeCheck | null;
}

export interface EnvelopeCheck {
  exceeded: boolean;
  excess: number;
  first_exceeded: number | null;
  bound_max: number;
  error_max: number;
  tolerance: number;
  /** Sensor noise the tolerance allows for, m rms (measured on the pre-trigger readings). */
  noise: number;
}

export interface CaptureFull extends CaptureSummary {
  channels: string[];
  data: Record<string, number[]>;
  /** Predicted envelope of model_position - position per sample (simulation/envelope.py), null without one. */
  error_bound: number[] | null;
  error_bound_unit: "m";
}

export interface Linearized {
  stable: boolean;
  discrete_stable: boolean;
  max_discrete_pole_magnitude: number;
  sample_rate: number;
  dominant_mode: { omega_n: number; zeta: number } | null;
  modes: { omega_n: number; zeta: number; amplitude: number }[];
  zv_shaper: { times: number[]; amplitudes: number[] } | null;
  shaped_settling_time: number | null;
}
