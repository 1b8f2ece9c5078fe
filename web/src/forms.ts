// The operator's forms: each field's request key, label and rule; reading a form (nothing is
// sent unless every field parses); the message beside the form; the server's errors in an
// operator's words; and the live pose, reference and bound lines (numbers as format.ts has them).
import { ApiError } from "./api";
import { el } from "./dom";
import { type FieldError, type FieldSpec, medianRule, readFields } from "./numbers";
import type { BoundPartsUmDeg, DesiredInfo, FramesNeeded, StateResponse } from "./protocol.gen";
import { magnitudeLine, positionLine } from "./format";
import { POSE_FIELDS, boundArray, poseArray } from "./units";

export type Section = "capture" | "move" | "run" | "calibrate" | "noise" | "target" | "plan" | "halt";
export const AXIS_LABELS = ["x (µm)", "y (µm)", "z (µm)", "θx (°)", "θy (°)", "θz (°)"];
export const FORMS: Record<Exclude<Section, "halt">, FieldSpec[]> = {
  capture: [
    { id: "cap-frames", key: "frames", label: "Desired image: frames", integer: true, min: 1, max: 1000 },
    { id: "cap-median", key: "median_window", label: "Desired image: median window", integer: true, check: medianRule },
    { id: "cap-gauss", key: "gaussian_sigma", label: "Desired image: Gaussian σ", min: 0, max: 10 },
  ],
  move: POSE_FIELDS.map((f, i) => ({ id: `mv-${f}`, key: f, label: `Stage ${AXIS_LABELS[i]}` })),
  noise: [{ id: "noise-frames", key: "frames", label: "Noise map: frames", integer: true, min: 2, max: 1000 }],
  target: [{ id: "tgt-frames", key: "frames", label: "Target: frames", integer: true, min: 1, max: 1000 }],
  plan: [
    { id: "plan-repeat", key: "repeat", label: "Plan: repeat", integer: true, min: 1, max: 1000 },
    { id: "plan-dwell", key: "dwell_s", label: "Plan: dwell (s)", min: 0, max: 3600 },
  ],
  calibrate: [
    { id: "cal-box-um", key: "box_um", label: "Calibration: box (µm)", min: 1, max: 1000 },
    { id: "cal-box-deg", key: "box_deg", label: "Calibration: box (°)", min: 0.01, max: 5 },
    { id: "cal-frames", key: "frames", label: "Calibration: frames", integer: true, min: 1, max: 64 },
  ],
  run: [
    { id: "run-lambda", key: "lambda", label: "Run: λ", above: 0, max: 100 },
    { id: "run-mu", key: "mu", label: "Run: μ", min: 0, max: 1e6 },
    { id: "run-frames", key: "frames", label: "Run: frames", integer: true, min: 1, max: 1000 },
    { id: "run-median", key: "median_window", label: "Run: median window", integer: true, check: medianRule },
    { id: "run-gauss", key: "gaussian_sigma", label: "Run: Gaussian σ", min: 0, max: 10 },
    { id: "run-maxit", key: "max_iterations", label: "Run: max iterations", integer: true, min: 1, max: 100000 },
  ],
};

/// The server's words for an operator: what went wrong and what to do, without parser or
/// protocol wording.
export function humanize(e: ApiError, label?: string): string {
  const m = e.message;
  const who = label ? `${label}: ` : "";
  if (e.status === 401) return "The server needs a token, or this one is wrong.";
  if (e.status === 403) return "This token is read-only: use the operator's token to do this.";
  if (e.status === 409) {
    const run = /run (\d+) is active/.exec(m);
    if (run) return `A run is active (run ${run[1]}): stop it first.`;
    const plan = /plan (\d+) is active/.exec(m);
    if (plan) return `A plan is active (plan ${plan[1]}): stop it first.`;
    // The page's own control, not the request's field.
    if (/send "replace": true/.test(m)) return `${m.charAt(0).toUpperCase()}${m.slice(1).replace(/delete it, or send "replace": true/, 'delete it, or tick "replace" to overwrite it')}.`;
    if (/halted/.test(m)) return "Halted by the operator before this finished. Send it again if you still want it.";
    return m.charAt(0).toUpperCase() + m.slice(1);
  }
  if (e.status === 412) {
    if (/desired image/.test(m)) return "Capture a desired image first.";
    return m.charAt(0).toUpperCase() + m.slice(1) + (m.endsWith(".") ? "" : ".");
  }
  if (e.status === 422 || e.status === 400) {
    if (/expected (u32|u64|usize|i64|an? (non-negative )?integer)|whole|fraction|non-negative integer/.test(m)) return `${who}must be a whole number.`;
    if (/invalid type/.test(m)) return `${who}must be a number.`;
    return `${who}${m.replace(/ at line \d+ column \d+$/, "")}.`.replace(/\.\.$/, ".");
  }
  if (e.status === 507) return `No room for the run's records: ${m}.`;
  if (e.status >= 500) return `The lab could not do it: ${m}.`;
  return m;
}

/// The live pose line: six axes and the motion.
export function showPose(p: number[], motion: string): void {
  el("pose").textContent = `${positionLine(p)} — ${motion}`;
}

/// What the runs servo to: the desired image in memory, or, during a run to a stored target,
/// the target (named), with when and where it was captured.
export function referenceLine(d: DesiredInfo | null | undefined): string {
  if (!d) return "no desired image yet";
  const when = new Date(d.captured_at * 1000).toLocaleTimeString();
  return `${d.target ? `target ${d.target}, ` : ""}captured ${when} at (${positionLine(poseArray(d.pose))}), ${d.frames} frames`;
}

/// A precision bound on one line (significant digits; "—" where an axis is unobservable).
export function boundLine(b: StateResponse["precision_bound"]): string {
  return magnitudeLine(boundArray(b));
}

/// The bound's parts in an operator's words: the accuracy (the desired image's own noise, the
/// same offset on every visit), the repeatability (what differs visit to visit: the current
/// images and the stage), and how many desired frames reach the accuracy asked or, by default,
/// the repeatability.
export function partsLine(p: BoundPartsUmDeg | null | undefined, needed?: FramesNeeded | null): string {
  if (!p) return "—";
  let s = `accuracy ${magnitudeLine(boundArray(p.desired))} (the desired image's noise: the same offset on every visit); ` +
    `repeatability ${magnitudeLine(boundArray(p.repeatability))} per visit (images and stage)`;
  if (needed) {
    const goal = needed.asked ? "the accuracy asked" : "an accuracy within the repeatability";
    s += needed.frames === null || needed.frames === undefined
      ? `; no number of desired frames up to 1000 reaches ${goal}`
      : `; ${needed.frames} desired frame${needed.frames === 1 ? "" : "s"} reach ${goal}`;
  }
  return s;
}

/// The forms' messages and requests: one place says what a request did, beside its form.
export class Forms {
  constructor(
    private readonly decimal: string,
    /// Called after every request that succeeded (the page re-reads the state).
    private readonly done: () => void,
  ) {}

  /// A message beside the form that caused it; it is replaced when it stops being true.
  say(section: Section, text: string, error = false): void {
    const m = el(`msg-${section}`);
    m.textContent = text;
    m.className = section === "halt" ? `status${error ? " error" : ""}` : `msg${error ? " error" : ""}`;
  }

  message(section: Section): string {
    return el(`msg-${section}`).textContent ?? "";
  }

  /// Reads a form: the body, or nothing sent and every bad field outlined and named.
  read(section: Exclude<Section, "halt">): Record<string, number> | null {
    const specs = FORMS[section];
    for (const f of specs) el(f.id).classList.remove("invalid");
    const r = readFields(specs, (id) => el<HTMLInputElement>(id).value, this.decimal);
    if (r.ok) return r.body;
    this.refuse(section, r.errors);
    return null;
  }

  private refuse(section: Section, errors: FieldError[]): void {
    for (const e of errors) el(e.id).classList.add("invalid");
    el(errors[0]!.id).focus();
    this.say(section, `Nothing sent. ${errors.map((e) => `${e.label}: ${e.reason}`).join("; ")}.`, true);
  }

  /// Sends a request on behalf of a form: `ok` beside it when it succeeds, else the server's
  /// reason in an operator's words with the field it names outlined.
  async act<T>(section: Section, f: () => Promise<T>, ok: string): Promise<T | undefined> {
    this.say(section, "");
    try {
      const r = await f();
      this.say(section, ok);
      this.done();
      return r;
    } catch (e) {
      if (e instanceof ApiError) {
        const spec = section === "halt" ? undefined : FORMS[section].find((s) => s.key === e.field);
        if (spec) el(spec.id).classList.add("invalid");
        this.say(section, humanize(e, spec?.label), true);
        if (e.status === 401) el("token-bar").hidden = false;
      } else {
        this.say(section, `The server could not be reached: ${String(e)}`, true);
      }
      return undefined;
    }
  }
}
