// Named aliases of the generated OpenAPI types (schema.d.ts): the panel imports the backend's shapes from
// here, never a hand-written copy. Only JSON Schema documents (the catalog's parameter schemas, which are
// data rather than API models) are typed by hand.
import type { components } from "./schema";

type Schemas = components["schemas"];

export type RigStatus = Schemas["RigStatus"];
export type Trip = Schemas["Trip"];
export type TripCause = Schemas["Trip"]["cause"];
export type ControllerState = Schemas["ControllerRef"];
export type LoopStats = Schemas["LoopStats"];
/** A controller of the catalog, its parameter schema read as a JSON Schema document. */
export type CatalogController = Omit<Schemas["CatalogController"], "schema"> & { schema: JsonSchema };
/** A plant of the catalog and its controllers, their parameter schemas read as JSON Schema documents. */
export type CatalogPlant = Omit<Schemas["CatalogPlant"], "schema" | "controllers"> & {
  schema: JsonSchema;
  controllers: Record<string, CatalogController>;
};
export type Catalog = Omit<Schemas["Catalog"], "plants"> & { plants: Record<string, CatalogPlant> };
export type CaptureSummary = Schemas["CaptureSummary"];
export type CaptureFull = Schemas["CaptureFull"];
export type CaptureMetrics = Schemas["Metrics"];
export type EnvelopeCheck = Schemas["EnvelopeCheck"];
export type Linearization = Schemas["Linearization"];
export type ScenarioResult = Schemas["ScenarioResult"];

// The stream's JSON messages (backend/messages.py, docs/stream.md)
export type StreamMessage = Schemas["StreamMessage"];
export type HelloMessage = Schemas["Hello"];
export type EventMessage = Extract<StreamMessage, { type: "event" }>;
export type ReplyMessage = Schemas["ReplyOk"] | Schemas["ReplyRefused"];

/** A JSON Schema document (a parameter model's, from the catalog): what the schema-driven forms read. */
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
