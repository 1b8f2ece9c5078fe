// The Move form: six target fields (absolute, or relative to the pose), filled from the current
// or the desired pose; what it says when its move ends; and its targets cleared when the stage
// moved by other means (a run, a halt, another client's move), so that "relative" cannot move the stage
// again by an old amount.
//
// A move ends when the state's `moves` has reached the move's number and `motion` is not
// `moving` (see `MoveResponse`): the stream sends the latest state, not every one, so a short
// move's `moving` may never be seen, and the reply and the stream race each other.
import type { Api } from "./api";
import { el } from "./dom";
import { AXIS_LABELS, FORMS, type Forms } from "./forms";
import type { MoveResponse, PoseUmDeg, StateResponse } from "./protocol.gen";
import { angle, length } from "./format";
import { bound } from "./numbers";
import { POSE_FIELDS, poseArray } from "./units";

/// Closer than this to its target, a stage is at it: 10 nm, 1e-4° (1.7 µrad), ten times the
/// SmarPod's resolution.
export const AT_TARGET_UM = 0.01;
export const AT_TARGET_DEG = 1e-4;

/// Whether move `n` has ended, from one state: commanded (or a later one), neither moving nor
/// settling (at the target, its control loop still ringing down).
export function moveEnded(n: number, moves: number, motion: string): boolean {
  return moves >= n && motion !== "moving" && motion !== "settling";
}

/// What to say when a move ends: at the target, or how far from it (translation in µm and
/// rotation in degrees, the largest axis of each).
export function endOfMove(target: number[], pose: number[]): string {
  const off = (from: number, to: number): number => Math.max(...target.slice(from, to).map((t, i) => Math.abs(t - pose[from + i]!)));
  const t = off(0, 3);
  const r = off(3, 6);
  if (!(t <= AT_TARGET_UM && r <= AT_TARGET_DEG)) return `Stopped off the target: by ${length(t)}, ${angle(r)}.`;
  return "At the target.";
}

export class MoveForm {
  /// A request is on its way (its number is not known yet).
  private sending = false;
  /// The move this form sent, until it ends.
  private pending: { number: number; target: number[] } | null = null;
  /// The number of the last move this form sent.
  private own = 0;
  /// The latest stage state seen (from the stream or a state read).
  private moves = 0;
  private motion = "";
  private pose: number[] | null = null;

  constructor(
    private readonly api: Api,
    private readonly forms: Forms,
  ) {}

  build(): void {
    const box = el("move-fields");
    POSE_FIELDS.forEach((f, i) => {
      const label = document.createElement("label");
      label.innerHTML = `<span>${AXIS_LABELS[i]}</span><input id="mv-${f}" type="text" inputmode="decimal" autocomplete="off"><small id="lim-${f}"></small>`;
      box.appendChild(label);
    });
  }

  /// The travel, from the state: an absolute move stays in it, a relative one within its span,
  /// checked here with the travel's own numbers (the page showed −6000 … 6000 and the server
  /// answered "must be −12000 to 12000").
  private travel: { lo: number[]; hi: number[] } | null = null;

  showLimits(s: StateResponse): void {
    if (!s.limits) return;
    const lo = poseArray(s.limits.min);
    const hi = poseArray(s.limits.max);
    this.travel = { lo, hi };
    POSE_FIELDS.forEach((f, i) => {
      el(`lim-${f}`).textContent = `${bound(lo[i]!)} … ${bound(hi[i]!)}`;
    });
  }

  fill(p: PoseUmDeg | null | undefined, what: string): void {
    if (!p) {
      this.forms.say("move", what === "the current pose" ? "The stage's pose is not known yet." : "No desired image yet.", true);
      return;
    }
    const a = poseArray(p);
    POSE_FIELDS.forEach((f, i) => {
      el<HTMLInputElement>(`mv-${f}`).value = String(Number(a[i]!.toFixed(i < 3 ? 3 : 5)));
    });
    el<HTMLInputElement>("mv-relative").checked = false;
    this.forms.say("move", `Filled in with ${what} (absolute).`);
  }

  async send(): Promise<void> {
    const relative = el<HTMLInputElement>("mv-relative").checked;
    const t = this.travel;
    FORMS.move.forEach((spec, i) => {
      spec.min = t ? (relative ? t.lo[i]! - t.hi[i]! : t.lo[i]) : undefined;
      spec.max = t ? (relative ? t.hi[i]! - t.lo[i]! : t.hi[i]) : undefined;
    });
    const fields = this.forms.read("move");
    if (!fields) return;
    if (Object.keys(fields).length === 0) {
      this.forms.say("move", "Nothing sent: fill in at least one axis (or use Current pose / Desired pose).", true);
      return;
    }
    this.sending = true;
    const r = await this.forms.act("move", () => this.api.post<MoveResponse>("/api/stage/move", { ...fields, relative }), "Moving…");
    this.sending = false;
    if (!r) return;
    this.own = Math.max(this.own, r.move);
    this.pending = { number: r.move, target: poseArray(r.target) };
    // The stream may have said it all before the reply came.
    this.check();
  }

  /// The stage's state, from the stream or a state read. A move number that is neither this
  /// form's nor one seen before is another client's move: the targets are stale. (Runs and
  /// halts clear them through `stale`.)
  onStage(motion: string | null | undefined, moves: number | null | undefined, pose: PoseUmDeg | null | undefined): void {
    const n = moves ?? 0;
    if (this.motion !== "" && !this.sending && n > Math.max(this.moves, this.own)) this.stale("another client moved the stage");
    this.moves = Math.max(this.moves, n);
    this.motion = motion ?? "";
    if (pose) this.pose = poseArray(pose);
    this.check();
  }

  private check(): void {
    const p = this.pending;
    if (!p || !this.pose || !moveEnded(p.number, this.moves, this.motion)) return;
    this.pending = null;
    if (this.forms.message("move") === "Moving…") this.forms.say("move", endOfMove(p.target, this.pose));
  }

  /// Clears the targets after a motion the form did not send, and says why.
  stale(why: string): void {
    let had = false;
    for (const f of POSE_FIELDS) {
      const i = el<HTMLInputElement>(`mv-${f}`);
      if (i.value.trim() !== "") had = true;
      i.value = "";
      i.classList.remove("invalid");
    }
    this.pending = null;
    if (had) this.forms.say("move", `Targets cleared: ${why}. Fill them again, or use Current pose / Desired pose.`);
  }
}
