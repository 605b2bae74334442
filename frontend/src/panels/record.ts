// A record the replay and spectrum views act on: a stored capture, an experiment run or an
// identification, named for the operator, its store id found when it is needed (a capture the panel
// shows is known by the rig's number until the store has it).

export type RecordKind = "capture" | "run" | "identification";

export interface RecordRef {
  kind: RecordKind;
  /** ``capture #4``, ``run 17``. */
  label: string;
  /** The record's id in the store (/api/captures, /api/runs, /api/identifications), null: not stored (yet). */
  resolve: () => Promise<number | null>;
}
