// Forms generated from a JSON Schema (the catalog's pydantic schemas): one field per property, with its
// bounds, unit, default and description; numbers get a slider and a number box; invalid input is shown
// inline and the form reports itself invalid, so the caller never sends it.
import type { JsonSchema } from "../api/types";
import { fmt, unitLabel } from "../units";

export interface FormResult {
  valid: boolean;
  value: Record<string, unknown>;
  errors: Record<string, string>;
}

export interface SchemaFormOptions {
  /** Unique prefix for element ids (labels point at inputs by id). */
  idPrefix: string;
  /** Called after the user commits a change (slider released, number entered, select changed). */
  onCommit?: (result: FormResult, field: string) => void;
  /** Called on every input event (live validation); default: nothing. */
  onInput?: (result: FormResult, field: string) => void;
}

interface Field {
  name: string;
  root: HTMLElement;
  read(): { ok: true; value: unknown } | { ok: false; error: string };
  write(value: unknown): void;
  setError(message: string | null): void;
  setDisabled(disabled: boolean): void;
}

/** Resolve ``$ref`` against the root's ``$defs``. */
export function resolveRef(schema: JsonSchema, root: JsonSchema): JsonSchema {
  if (schema.$ref) {
    const name = schema.$ref.replace(/^#\/\$defs\//, "");
    const target = root.$defs?.[name];
    if (!target) throw new Error(`unknown $ref ${schema.$ref}`);
    return { ...target, ...schema, $ref: undefined };
  }
  return schema;
}

/** ``anyOf [X, null]`` -> (X, nullable=true); anything else -> (schema, false). Outer unit/description kept. */
export function unwrapNullable(schema: JsonSchema): { inner: JsonSchema; nullable: boolean } {
  if (schema.anyOf && schema.anyOf.length === 2) {
    const nonNull = schema.anyOf.filter((s) => s.type !== "null");
    if (nonNull.length === 1) {
      const { anyOf: _drop, ...outer } = schema;
      return { inner: { ...nonNull[0], ...outer }, nullable: true };
    }
  }
  return { inner: schema, nullable: false };
}

/** The bound violated by ``v``, as a message, or null. */
export function checkNumber(v: number, s: JsonSchema): string | null {
  if (!Number.isFinite(v)) return "must be a finite number";
  if (s.type === "integer" && !Number.isInteger(v)) return "must be a whole number";
  if (s.minimum !== undefined && v < s.minimum) return `must be ≥ ${fmt(s.minimum)}`;
  if (s.exclusiveMinimum !== undefined && v <= s.exclusiveMinimum) return `must be > ${fmt(s.exclusiveMinimum)}`;
  if (s.maximum !== undefined && v > s.maximum) return `must be ≤ ${fmt(s.maximum)}`;
  if (s.exclusiveMaximum !== undefined && v >= s.exclusiveMaximum) return `must be < ${fmt(s.exclusiveMaximum)}`;
  return null;
}

/** Parse a number typed by a person: accepts "1e-3", " 2.5 "; refuses "", "abc", "1,5". */
export function parseNumber(text: string): number | null {
  const t = text.trim();
  if (t === "" || !/^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/.test(t)) return null;
  return Number(t);
}

/**
 * Slider range for a number: a span around the current value (a quarter to four times it, on its side of
 * zero; around the default, or ±1, at zero), clipped to the schema's bounds, so the slider never offers a
 * sign or a value the bounds forbid.
 */
export function sliderRange(s: JsonSchema, current: number): { min: number; max: number } {
  const ref = current !== 0 ? current : Math.abs(Number(s.default ?? 0)) || 1;
  let [min, max] = current !== 0 ? [current / 4, current * 4].sort((a, b) => a - b) : [-ref, ref];
  if (current === 0 && Number(s.default ?? 0) > 0) min = 0;
  if (current === 0 && Number(s.default ?? 0) < 0) max = 0;
  const lo = s.minimum ?? s.exclusiveMinimum;
  const hi = s.maximum ?? s.exclusiveMaximum;
  if (lo !== undefined && lo <= current && lo >= min - Math.abs(ref)) min = lo; // reach a nearby bound
  if (hi !== undefined && hi >= current && hi <= max + Math.abs(ref)) max = hi;
  if (lo !== undefined) min = Math.max(min, lo);
  if (hi !== undefined) max = Math.min(max, hi);
  const tiny = (max - min) / 1000 || 1e-12;
  if (s.exclusiveMinimum !== undefined && min <= s.exclusiveMinimum) min = s.exclusiveMinimum + tiny;
  if (s.exclusiveMaximum !== undefined && max >= s.exclusiveMaximum) max = s.exclusiveMaximum - tiny;
  if (!(max > min)) max = min + tiny;
  return { min, max };
}

/** How long keyboard steps on a slider are gathered into one commit, ms. */
export const KEY_DEBOUNCE_MS = 600;

function el<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Record<string, string> = {}, text?: string) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function title(name: string, s: JsonSchema): string {
  return name; // the thesis's symbol names (k_mp, zeta_m) are what engineers know; pydantic's titles are not
}

function defaultText(s: JsonSchema, nullable: boolean): string {
  if (s.default === undefined) return "";
  if (s.default === null) return nullable ? "default: automatic" : "";
  if (Array.isArray(s.default)) return `default: ${JSON.stringify(s.default)}`;
  return `default: ${typeof s.default === "number" ? fmt(s.default) : String(s.default)}`;
}

class FieldShell {
  root: HTMLElement;
  error: HTMLElement;
  controlId: string;
  describedBy: string;
  constructor(id: string, name: string, s: JsonSchema, nullable: boolean, labelTarget = true) {
    this.controlId = id;
    this.root = el("div", { class: "field", "data-field": name });
    const label = el(labelTarget ? "label" : "span", labelTarget ? { for: id, class: "field-label" } : { class: "field-label", id: `${id}-label` });
    label.append(el("span", { class: "field-name" }, title(name, s)));
    const unit = unitLabel(s.unit);
    if (unit) label.append(el("span", { class: "field-unit" }, ` [${unit}]`));
    this.root.append(label);
    const hintText = [s.description ?? "", defaultText(s, nullable), boundsText(s)].filter(Boolean).join(" · ");
    const hint = el("div", { class: "field-hint", id: `${id}-hint` }, hintText);
    this.error = el("div", { class: "field-error", id: `${id}-error`, role: "alert", "aria-live": "polite" });
    this.describedBy = `${id}-hint ${id}-error`;
    this.root.append(hint, this.error);
  }
  setError(message: string | null, controls: HTMLElement[]) {
    this.error.textContent = message ?? "";
    this.root.classList.toggle("invalid", !!message);
    for (const c of controls) c.setAttribute("aria-invalid", message ? "true" : "false");
  }
}

function boundsText(s: JsonSchema): string {
  const parts: string[] = [];
  if (s.minimum !== undefined) parts.push(`≥ ${fmt(s.minimum)}`);
  if (s.exclusiveMinimum !== undefined) parts.push(`> ${fmt(s.exclusiveMinimum)}`);
  if (s.maximum !== undefined) parts.push(`≤ ${fmt(s.maximum)}`);
  if (s.exclusiveMaximum !== undefined) parts.push(`< ${fmt(s.exclusiveMaximum)}`);
  return parts.length ? `range ${parts.join(", ")}` : "";
}

function numberField(id: string, name: string, s: JsonSchema, nullable: boolean, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, nullable);
  const row = el("div", { class: "field-row" });
  const box = el("input", { id, type: "text", inputmode: "decimal", class: "num", "aria-describedby": shell.describedBy, autocomplete: "off", spellcheck: "false" });
  const slider = el("input", { type: "range", class: "slider", "aria-label": `${name} slider`, step: "any", tabindex: "-1" });
  let auto: HTMLInputElement | null = null;
  if (nullable) {
    auto = el("input", { type: "checkbox", id: `${id}-auto`, class: "auto" });
    const autoLabel = el("label", { for: `${id}-auto`, class: "auto-label" }, "auto");
    row.append(auto, autoLabel);
    auto.addEventListener("change", () => {
      syncAuto();
      fire(true);
    });
  }
  row.append(box, slider);
  shell.root.insertBefore(row, shell.root.querySelector(".field-hint"));
  const sliderSteps = 1000;
  const setSlider = (v: number) => {
    const r = sliderRange(s, v);
    slider.min = String(r.min);
    slider.max = String(r.max);
    slider.step = s.type === "integer" ? "1" : String((r.max - r.min) / sliderSteps);
    slider.value = String(v);
  };
  const syncAuto = () => {
    const isAuto = !!auto?.checked;
    box.disabled = isAuto || disabled;
    slider.disabled = isAuto || disabled;
    if (isAuto) shell.setError(null, [box]);
  };
  let disabled = false;
  box.addEventListener("input", () => {
    const v = parseNumber(box.value);
    if (v !== null && !checkNumber(v, s)) {
      const r = sliderRange(s, v);
      if (v >= r.min && v <= r.max) slider.value = String(v);
    }
    fire(false);
  });
  box.addEventListener("change", () => fire(true));
  box.addEventListener("keydown", (e) => {
    if (e.key === "Enter") {
      e.preventDefault();
      fire(true);
    }
  });
  // one commit per gesture: on release of the pointer (never while dragging), keyboard steps gathered
  // into one after KEY_DEBOUNCE_MS, and nothing when the value did not change
  let dragging = false;
  let keyTimer: ReturnType<typeof setTimeout> | undefined;
  let startValue = "";
  const release = () => {
    clearTimeout(keyTimer);
    keyTimer = undefined;
    if (box.value === startValue) return;
    startValue = box.value;
    const v = parseNumber(box.value);
    if (v !== null) setSlider(v);
    fire(true);
  };
  slider.addEventListener("pointerdown", () => {
    dragging = true;
    if (keyTimer === undefined) startValue = box.value;
  });
  const up = () => {
    if (!dragging) return;
    dragging = false;
    release();
  };
  slider.addEventListener("pointerup", up);
  slider.addEventListener("pointercancel", up);
  slider.addEventListener("lostpointercapture", up);
  slider.addEventListener("keydown", () => {
    if (keyTimer === undefined) startValue = box.value;
    clearTimeout(keyTimer);
    keyTimer = setTimeout(release, KEY_DEBOUNCE_MS);
  });
  slider.addEventListener("input", () => {
    const v = Number(slider.value);
    box.value = s.type === "integer" ? String(Math.round(v)) : String(Number(v.toPrecision(5)));
    fire(false);
  });
  slider.addEventListener("change", () => {
    if (dragging || keyTimer !== undefined) return; // the release or the debounce commits
    release();
  });
  return {
    name,
    root: shell.root,
    read() {
      if (auto?.checked) return { ok: true, value: null };
      const v = parseNumber(box.value);
      if (v === null) return { ok: false, error: box.value.trim() === "" ? "a value is required" : "not a number" };
      const bad = checkNumber(v, s);
      return bad ? { ok: false, error: bad } : { ok: true, value: v };
    },
    write(value) {
      if (auto) auto.checked = value === null || value === undefined;
      const v = typeof value === "number" ? value : typeof s.default === "number" ? s.default : 0;
      box.value = value === null || value === undefined ? (auto ? "" : String(v)) : String(value);
      startValue = box.value;
      setSlider(v);
      syncAuto();
    },
    setError: (m) => shell.setError(m, [box]),
    setDisabled(d) {
      disabled = d;
      if (auto) auto.disabled = d;
      syncAuto();
    },
  };
}

function enumField(id: string, name: string, s: JsonSchema, nullable: boolean, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, nullable);
  const select = el("select", { id, "aria-describedby": shell.describedBy });
  for (const option of s.enum ?? []) select.append(el("option", { value: String(option) }, String(option)));
  if (nullable) select.append(el("option", { value: "" }, "(automatic)"));
  select.addEventListener("change", () => fire(true));
  shell.root.insertBefore(select, shell.root.querySelector(".field-hint"));
  return {
    name,
    root: shell.root,
    read: () => ({ ok: true, value: select.value === "" && nullable ? null : select.value }),
    write: (v) => void (select.value = v === null || v === undefined ? "" : String(v)),
    setError: (m) => shell.setError(m, [select]),
    setDisabled: (d) => void (select.disabled = d),
  };
}

function boolField(id: string, name: string, s: JsonSchema, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, false);
  const box = el("input", { id, type: "checkbox", "aria-describedby": shell.describedBy });
  box.addEventListener("change", () => fire(true));
  shell.root.insertBefore(box, shell.root.querySelector(".field-hint"));
  return {
    name,
    root: shell.root,
    read: () => ({ ok: true, value: box.checked }),
    write: (v) => void (box.checked = !!v),
    setError: (m) => shell.setError(m, [box]),
    setDisabled: (d) => void (box.disabled = d),
  };
}

function textField(id: string, name: string, s: JsonSchema, nullable: boolean, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, nullable);
  const box = el("input", { id, type: "text", "aria-describedby": shell.describedBy, autocomplete: "off" });
  box.addEventListener("input", () => fire(false));
  box.addEventListener("change", () => fire(true));
  shell.root.insertBefore(box, shell.root.querySelector(".field-hint"));
  return {
    name,
    root: shell.root,
    read() {
      const v = box.value;
      if (v === "" && nullable) return { ok: true, value: null };
      if (s.minLength !== undefined && v.length < s.minLength) return { ok: false, error: `at least ${s.minLength} characters` };
      if (s.maxLength !== undefined && v.length > s.maxLength) return { ok: false, error: `at most ${s.maxLength} characters` };
      return { ok: true, value: v };
    },
    write: (v) => void (box.value = v === null || v === undefined ? "" : String(v)),
    setError: (m) => shell.setError(m, [box]),
    setDisabled: (d) => void (box.disabled = d),
  };
}

/** A list of numbers typed as "0, 0.0012"; empty means null where the schema allows it. */
function numberListField(id: string, name: string, s: JsonSchema, nullable: boolean, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, nullable);
  const box = el("input", { id, type: "text", class: "list", placeholder: nullable ? "automatic (empty)" : "", "aria-describedby": shell.describedBy, autocomplete: "off" });
  box.addEventListener("input", () => fire(false));
  box.addEventListener("change", () => fire(true));
  shell.root.insertBefore(box, shell.root.querySelector(".field-hint"));
  const item = s.items ?? {};
  return {
    name,
    root: shell.root,
    read() {
      const t = box.value.trim();
      if (t === "") return nullable ? { ok: true, value: null } : { ok: false, error: "a list of numbers is required" };
      const parts = t.replace(/^\[|\]$/g, "").split(/[,\s]+/).filter(Boolean);
      const out: number[] = [];
      for (const p of parts) {
        const v = parseNumber(p);
        if (v === null) return { ok: false, error: `${JSON.stringify(p)} is not a number` };
        const bad = checkNumber(v, item);
        if (bad) return { ok: false, error: `${p}: ${bad}` };
        out.push(v);
      }
      if (s.minItems !== undefined && out.length < s.minItems) return { ok: false, error: `needs at least ${s.minItems} values` };
      if (s.maxItems !== undefined && out.length > s.maxItems) return { ok: false, error: `at most ${s.maxItems} values` };
      return { ok: true, value: out };
    },
    write: (v) => void (box.value = Array.isArray(v) ? v.map((x) => String(x)).join(", ") : ""),
    setError: (m) => shell.setError(m, [box]),
    setDisabled: (d) => void (box.disabled = d),
  };
}

/** A list of objects (e.g. shaper modes): one sub-form per item, with add and remove buttons. */
function objectListField(id: string, name: string, s: JsonSchema, root: JsonSchema, nullable: boolean, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, nullable, false);
  const itemSchema = resolveRef(s.items ?? {}, root);
  const list = el("div", { class: "object-list", role: "group", "aria-labelledby": `${id}-label` });
  const add = el("button", { type: "button", class: "small" }, `+ add ${name.replace(/s$/, "")}`);
  shell.root.insertBefore(list, shell.root.querySelector(".field-hint"));
  shell.root.insertBefore(add, shell.root.querySelector(".field-hint"));
  let items: SchemaForm[] = [];
  let counter = 0;
  let disabled = false;
  const min = s.minItems ?? 0;
  const render = () => {
    list.replaceChildren();
    items.forEach((f, i) => {
      const box = el("fieldset", { class: "object-item" });
      box.append(el("legend", {}, `${name} ${i + 1}`));
      box.append(f.element);
      const remove = el("button", { type: "button", class: "small", "aria-label": `remove ${name} ${i + 1}` }, "remove");
      remove.disabled = disabled || items.length <= min;
      remove.addEventListener("click", () => {
        items.splice(i, 1);
        render();
        fire(true);
      });
      box.append(remove);
      list.append(box);
    });
    add.disabled = disabled || (s.maxItems !== undefined && items.length >= s.maxItems);
  };
  const makeItem = (value: Record<string, unknown>) =>
    new SchemaForm({ ...itemSchema, $defs: root.$defs }, value, {
      idPrefix: `${id}-${counter++}`,
      onCommit: () => fire(true),
      onInput: () => fire(false),
    });
  add.addEventListener("click", () => {
    const last = items.length ? items[items.length - 1].result().value : defaultsOf(itemSchema, root);
    items.push(makeItem(last));
    render();
    fire(true);
  });
  return {
    name,
    root: shell.root,
    read() {
      const values: unknown[] = [];
      for (const [i, f] of items.entries()) {
        const r = f.result();
        if (!r.valid) return { ok: false, error: `${name} ${i + 1}: ${Object.entries(r.errors).map(([k, v]) => `${k} ${v}`).join(", ")}` };
        values.push(r.value);
      }
      if (values.length < min) return { ok: false, error: `needs at least ${min}` };
      return { ok: true, value: values };
    },
    write(v) {
      const arr = Array.isArray(v) ? v : Array.isArray(s.default) ? s.default : [];
      items = arr.map((x) => makeItem(x as Record<string, unknown>));
      items.forEach((f) => f.setDisabled(disabled));
      render();
    },
    setError: (m) => shell.setError(m, []),
    setDisabled(d) {
      disabled = d;
      items.forEach((f) => f.setDisabled(d));
      render();
    },
  };
}

/** A nested parameter model (e.g. a dual-stage controller's coarse and fine laws): its own sub-form in a group. */
function objectField(id: string, name: string, s: JsonSchema, root: JsonSchema, fire: (commit: boolean) => void): Field {
  const shell = new FieldShell(id, name, s, false, false);
  const box = el("fieldset", { class: "object-item", "aria-labelledby": `${id}-label` });
  shell.root.insertBefore(box, shell.root.querySelector(".field-hint"));
  let form = new SchemaForm({ ...s, $defs: root.$defs }, defaultsOf(s, root), { idPrefix: id, onCommit: () => fire(true), onInput: () => fire(false) });
  box.append(form.element);
  return {
    name,
    root: shell.root,
    read() {
      const r = form.result();
      if (!r.valid) return { ok: false, error: Object.entries(r.errors).map(([k, v]) => `${k} ${v}`).join(", ") };
      return { ok: true, value: r.value };
    },
    write(v) {
      const values = v !== null && typeof v === "object" ? (v as Record<string, unknown>) : defaultsOf(s, root);
      form = new SchemaForm({ ...s, $defs: root.$defs }, values, { idPrefix: id, onCommit: () => fire(true), onInput: () => fire(false) });
      box.replaceChildren(form.element);
    },
    setError: (m) => shell.setError(m, []),
    setDisabled: (d) => form.setDisabled(d),
  };
}

/** The defaults of every property of an object schema. */
export function defaultsOf(schema: JsonSchema, root: JsonSchema = schema): Record<string, unknown> {
  const out: Record<string, unknown> = {};
  for (const [k, p] of Object.entries(schema.properties ?? {})) {
    const r = resolveRef(p, root);
    if (r.default !== undefined) out[k] = structuredClone(r.default);
  }
  return out;
}

export class SchemaForm {
  readonly element: HTMLElement;
  private fields: Field[] = [];

  constructor(
    readonly schema: JsonSchema,
    values: Record<string, unknown>,
    private readonly options: SchemaFormOptions,
  ) {
    this.element = el("div", { class: "schema-form" });
    const props = schema.properties ?? {};
    if (Object.keys(props).length === 0) {
      this.element.append(el("p", { class: "muted" }, "This controller has no parameters."));
    }
    for (const [name, raw] of Object.entries(props)) {
      const field = this.makeField(name, raw);
      this.fields.push(field);
      this.element.append(field.root);
    }
    this.setValues(values);
  }

  private makeField(name: string, raw: JsonSchema): Field {
    const id = `${this.options.idPrefix}-${name}`;
    const fire = (commit: boolean) => {
      const r = this.result();
      for (const f of this.fields) f.setError(r.errors[f.name] ?? null);
      (commit ? this.options.onCommit : this.options.onInput)?.(r, name);
    };
    const { inner: s0, nullable } = unwrapNullable(resolveRef(raw, this.schema));
    const s = resolveRef(s0, this.schema);
    if (s.enum) return enumField(id, name, s, nullable, fire);
    if (s.type === "number" || s.type === "integer") return numberField(id, name, s, nullable, fire);
    if (s.type === "boolean") return boolField(id, name, s, fire);
    if (s.type === "array") {
      const item = resolveRef(s.items ?? {}, this.schema);
      if (item.type === "object" || item.properties) return objectListField(id, name, { ...s, items: item }, this.schema, nullable, fire);
      return numberListField(id, name, s, nullable, fire);
    }
    if (s.type === "object" || s.properties) return objectField(id, name, s, this.schema, fire);
    return textField(id, name, s, nullable, fire);
  }

  /** The current value, valid or not, with a message per invalid field. */
  result(): FormResult {
    const value: Record<string, unknown> = {};
    const errors: Record<string, string> = {};
    for (const f of this.fields) {
      const r = f.read();
      if (r.ok) value[f.name] = r.value;
      else errors[f.name] = r.error;
    }
    return { valid: Object.keys(errors).length === 0, value, errors };
  }

  /** Show values (missing ones show the schema default). */
  setValues(values: Record<string, unknown>): void {
    const props = this.schema.properties ?? {};
    for (const f of this.fields) {
      const s = resolveRef(props[f.name], this.schema);
      f.write(f.name in values ? values[f.name] : s.default);
      f.setError(null);
    }
  }

  /** Show one field's value (e.g. the rig's, after a refusal), leaving the others as they are. */
  setValue(name: string, value: unknown): void {
    const f = this.fields.find((x) => x.name === name);
    if (!f) return;
    const s = resolveRef((this.schema.properties ?? {})[name], this.schema);
    f.write(value === undefined ? s.default : value);
    f.setError(null);
  }

  /** Show ``message`` under one field (null clears it). */
  setFieldError(name: string, message: string | null): void {
    this.fields.find((x) => x.name === name)?.setError(message);
  }

  /** Errors from the server (a 422's fields, keyed by "params.k_mp" or "k_mp"). */
  setServerErrors(fields: Record<string, string>): void {
    for (const f of this.fields) {
      const key = Object.keys(fields).find((k) => k === f.name || k.endsWith(`.${f.name}`) || k.startsWith(`${f.name}.`) || k.includes(`.${f.name}.`));
      f.setError(key ? fields[key] : null);
    }
  }

  /** Mark ``names`` as holding values not yet applied (every other field unmarked). */
  markPending(names: string[]): void {
    for (const f of this.fields) {
      f.root.classList.toggle("pending", names.includes(f.name));
      f.root.dataset.pending = String(names.includes(f.name));
    }
  }

  setDisabled(disabled: boolean): void {
    for (const f of this.fields) f.setDisabled(disabled);
  }

  /** Names of fields whose value differs from ``reference``. */
  changedFrom(reference: Record<string, unknown>): string[] {
    const r = this.result();
    return Object.keys(r.value).filter((k) => JSON.stringify(r.value[k]) !== JSON.stringify(reference[k] ?? null));
  }
}
