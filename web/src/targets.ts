// The Targets and plans panel: store a target here (name, frames), the stored targets with
// their thumbnail and pose (run to one with a click, delete one with two), a plan over named
// targets (order, repeat, dwell, on failure, approach) with its progress and stop, the recent
// plans, and a plan's summary (per target: visits, converged, the spread of the final poses).
// `planRequest`, `planLine` and `summaryRows` are pure (unit-tested).
import type { Api } from "./api";
import { el } from "./dom";
import { type Forms } from "./forms";
import { magnitudeLine, positionLine, sig } from "./format";
import type { Created, PlanInfo, PlanList, PlanRequest, PlanSummary, TargetInfo, TargetList, TargetSummary } from "./protocol.gen";
import { POSE_FIELDS, boundArray, poseArray } from "./units";

const NAME = /^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$/;

/// The plan the form describes: the names in order (commas or spaces between them), or why
/// there is none.
export function planRequest(
  names: string,
  numbers: Record<string, number>,
  onFailure: string,
  approach: boolean,
): PlanRequest | string {
  const list = names.split(/[\s,]+/).filter((n) => n.length > 0);
  if (list.length === 0) return "name the targets to visit, in order";
  const bad = list.find((n) => !NAME.test(n));
  if (bad !== undefined) return `"${bad}" is not a target name`;
  const dwell = numbers["dwell_s"];
  const steps = list.map((target) => ({
    target,
    ...(approach ? { approach: true } : {}),
    ...(dwell !== undefined && dwell > 0 ? { dwell_s: dwell } : {}),
  }));
  return { steps, repeat: numbers["repeat"] ?? 1, on_failure: onFailure };
}

/// A plan's progress in an operator's words.
export function planLine(p: PlanInfo): string {
  const where = p.state === "running" && p.pass > 0 ? `, pass ${p.pass} of ${p.repeat}, step ${p.step} of ${p.steps}` : "";
  const failed = p.failed > 0 ? `, ${p.failed} failed` : "";
  const run = p.run_id !== null && p.run_id !== undefined && p.state === "running" ? ` (run ${p.run_id})` : "";
  return `plan ${p.id}${p.name ? ` "${p.name}"` : ""}: ${p.state}, ${p.done} of ${p.total} steps${failed}${where}${run} — ${p.detail}`;
}

/// The mean and the largest |e_t| (µm) and |e_r| (°) of the converged visits' final errors, or
/// null without one.
export function finalErrorStats(t: TargetSummary): { meanT: number; maxT: number; meanR: number; maxR: number } | null {
  const norms = t.visits
    .filter((v) => v.state === "converged" && v.final_error)
    .map((v) => {
      const e = poseArray(v.final_error);
      return [Math.hypot(e[0]!, e[1]!, e[2]!), Math.hypot(e[3]!, e[4]!, e[5]!)] as const;
    });
  if (!norms.length) return null;
  const mean = (k: 0 | 1): number => norms.reduce((a, n) => a + n[k], 0) / norms.length;
  const max = (k: 0 | 1): number => Math.max(...norms.map((n) => n[k]));
  return { meanT: mean(0), maxT: max(0), meanR: mean(1), maxR: max(1) };
}

/// The largest ratio over the axes of the visits' σ to the bound's repeatability part (about 1
/// or less when the bound is honest; a stage that reports where it was sent shows less), or
/// null without both.
export function spreadOverBound(t: TargetSummary): number | null {
  const b = t.bound_parts?.repeatability;
  const std = t.repeatability_std;
  if (!b || !std) return null;
  const r = POSE_FIELDS.map((f) => {
    const bf = b[f];
    return bf !== null && bf !== undefined && bf > 0 ? Math.abs(std[f] ?? NaN) / bf : NaN;
  }).filter(Number.isFinite);
  return r.length ? Math.max(...r) : null;
}

/// The summary table: one row per target (visits, converged, median iterations, the mean and
/// largest final error, σ per axis, σ over the bound's repeatability on its worst axis, and the
/// offset every visit shares by the bound), in the page's one number format.
export function summaryRows(s: PlanSummary): string[][] {
  return s.targets.map((t) => {
    const e = finalErrorStats(t);
    return [
      t.target,
      String(t.visits.length),
      String(t.converged),
      t.median_iterations === null || t.median_iterations === undefined ? "—" : String(t.median_iterations),
      ...(e ? [e.meanT, e.maxT, e.meanR, e.maxR].map((v) => sig(v)) : ["—", "—", "—", "—"]),
      ...POSE_FIELDS.map((f) => sig(t.repeatability_std?.[f])),
      sig(spreadOverBound(t), 2),
      t.bound_parts ? magnitudeLine(boundArray(t.bound_parts.desired), 2) : "—",
    ];
  });
}

function cell(tr: HTMLTableRowElement, text: string): HTMLTableCellElement {
  const td = document.createElement("td");
  td.textContent = text;
  tr.appendChild(td);
  return td;
}

export class Targets {
  private active: number | null = null;
  /// The last plan end said beside the Plan form.
  private ended: { id: number; text: string; bad: boolean } | null = null;

  constructor(private readonly api: Api, private readonly forms: Forms) {
    el("form-target").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.store();
    });
    el("form-plan").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.startPlan();
    });
    el("btn-plan-stop").addEventListener("click", () => void this.stopPlan());
    el("btn-targets").addEventListener("click", () => void this.load());
    // A refusal stops being true once the name or "replace" changes.
    for (const id of ["tgt-name", "tgt-replace"]) {
      el(id).addEventListener("input", () => {
        if (el("msg-target").classList.contains("error")) this.forms.say("target", "");
      });
    }
  }

  /// The stored targets and the recent plans.
  async load(): Promise<void> {
    try {
      const list = await this.api.get<TargetList>("/api/targets");
      const body = el("targets-body");
      body.innerHTML = "";
      for (const t of list.targets) body.appendChild(this.row(t));
      el("targets-empty").hidden = list.targets.length > 0;
      const plans = await this.api.get<PlanList>("/api/plans?limit=10");
      const pb = el("plans-body");
      pb.innerHTML = "";
      for (const p of plans.plans) pb.appendChild(this.planRow(p.progress, p.created_at));
    } catch {
      /* shown by the state read (401, unreachable) */
    }
  }

  /// The state's plan: the active one's progress (stop enabled), else the last one's.
  showPlan(active: PlanInfo | null | undefined, last: PlanInfo | null | undefined): void {
    const p = active ?? last;
    el("plan-progress").textContent = p ? planLine(p) : "no plan yet";
    el("plan-progress").dataset["state"] = p?.state ?? "";
    this.active = active?.id ?? null;
    // The header says an active plan's place, so that a monitor sees it from anywhere.
    const head = el("plan-head");
    head.hidden = !active;
    head.textContent = active ? `plan ${active.id}: ${active.done} of ${active.total} steps${active.failed ? `, ${active.failed} failed` : ""}` : "";
    if (!document.body.classList.contains("read-only")) el("btn-plan-stop").toggleAttribute("disabled", this.active === null);
  }

  /// A `plan` message: its progress; at its end, the lists and its summary.
  onPlan(p: PlanInfo): void {
    this.showPlan(p.state === "running" ? p : null, p);
    if (p.state !== "running") {
      // How it ended replaces what was said of it (a stop's own answer may come later: see stopPlan).
      this.ended = { id: p.id, text: `Plan ${p.id} ${p.state}: ${p.detail}`, bad: p.state === "failed" || p.state === "interrupted" };
      this.forms.say("plan", this.ended.text, this.ended.bad);
      void this.load();
      void this.summary(p.id);
    }
  }

  private row(t: TargetInfo): HTMLTableRowElement {
    const tr = document.createElement("tr");
    tr.dataset["target"] = t.name;
    const img = document.createElement("img");
    img.className = "thumb";
    img.alt = `target ${t.name}`;
    void this.api.blobUrl(t.image).then((u) => (img.src = u), () => undefined);
    cell(tr, "").appendChild(img);
    cell(tr, t.name);
    // The actions beside the name: on a phone the long pose pushed them off-screen.
    const actions = cell(tr, "");
    cell(tr, positionLine(poseArray(t.pose)));
    cell(tr, `${new Date(t.captured_at * 1000).toLocaleString()}, ${t.frames} frames`);
    const run = document.createElement("button");
    run.type = "button";
    run.textContent = "Run to";
    run.className = "acts";
    run.title = `Servo to ${t.name} from where the stage is`;
    run.setAttribute("aria-label", `Run to ${t.name}`);
    run.addEventListener("click", () => void this.forms.act("target", () => this.api.post<Created>("/api/runs", { target: t.name }), `Run to ${t.name} started.`));
    const del = document.createElement("button");
    del.type = "button";
    del.textContent = "Delete";
    del.className = "acts";
    del.setAttribute("aria-label", `Delete ${t.name}`);
    del.addEventListener("click", () => {
      // Two clicks: the first asks.
      if (del.dataset["armed"] !== "1") {
        del.dataset["armed"] = "1";
        del.textContent = "Delete? click again";
        del.setAttribute("aria-label", `Delete ${t.name}? Press again to confirm`);
        return;
      }
      void this.forms
        .act("target", () => this.api.request("DELETE", `/api/targets/${encodeURIComponent(t.name)}`), `Target ${t.name} deleted.`)
        .then(() => this.load());
    });
    for (const b of [run, del]) b.disabled = document.body.classList.contains("read-only");
    actions.append(run, del);
    return tr;
  }

  private planRow(p: PlanInfo, created: number): HTMLTableRowElement {
    const tr = document.createElement("tr");
    tr.dataset["plan"] = String(p.id);
    tr.tabIndex = 0;
    tr.title = `Show plan ${p.id}'s summary (Enter)`;
    for (const c of [String(p.id), p.state, `${p.done} of ${p.total}${p.failed ? `, ${p.failed} failed` : ""}`, new Date(created * 1000).toLocaleString(), p.name ?? ""]) cell(tr, c);
    tr.addEventListener("click", () => void this.summary(p.id));
    tr.addEventListener("keydown", (e) => {
      if (e.key === "Enter") void this.summary(p.id);
    });
    return tr;
  }

  /// A plan's summary under the plans, with its CSV.
  async summary(id: number): Promise<void> {
    try {
      const s = await this.api.get<PlanSummary>(`/api/plans/${id}/summary`);
      el("summary-title").textContent = `Plan ${id}: ${s.plan.state} — the converged visits' final errors and spread`;
      const body = el("summary-body");
      body.innerHTML = "";
      for (const r of summaryRows(s)) {
        const tr = document.createElement("tr");
        for (const c of r) cell(tr, c);
        body.appendChild(tr);
      }
      el("plan-summary").hidden = false;
      el("plan-summary").dataset["plan"] = String(id);
      const a = el<HTMLAnchorElement>("dl-summary");
      a.onclick = (e) => {
        e.preventDefault();
        void this.api.blobUrl(`/api/plans/${id}/summary.csv`).then((u) => {
          const link = document.createElement("a");
          link.href = u;
          link.download = `plan-${id}-summary.csv`;
          link.click();
        });
      };
    } catch {
      /* a plan that is gone: nothing to show */
    }
  }

  private async store(): Promise<void> {
    const body = this.forms.read("target");
    if (!body) return;
    const name = el<HTMLInputElement>("tgt-name").value.trim();
    if (!NAME.test(name)) {
      el("tgt-name").classList.add("invalid");
      this.forms.say("target", "Nothing sent. Target: a name of letters, digits, '.', '_' or '-', starting with a letter or digit.", true);
      return;
    }
    el("tgt-name").classList.remove("invalid");
    const replace = el<HTMLInputElement>("tgt-replace").checked;
    const r = await this.forms.act("target", () => this.api.post<TargetInfo>("/api/targets", { ...body, name, replace }), `Target ${name} stored.`);
    if (r) void this.load();
  }

  private async startPlan(): Promise<void> {
    const numbers = this.forms.read("plan");
    if (!numbers) return;
    const req = planRequest(
      el<HTMLInputElement>("plan-steps").value,
      numbers,
      el<HTMLSelectElement>("plan-failure").value,
      el<HTMLInputElement>("plan-approach").checked,
    );
    if (typeof req === "string") {
      el("plan-steps").classList.add("invalid");
      this.forms.say("plan", `Nothing sent. Plan: ${req}.`, true);
      return;
    }
    el("plan-steps").classList.remove("invalid");
    const r = await this.forms.act("plan", () => this.api.post<Created>("/api/plans", req), "Plan started.");
    if (r) {
      this.forms.say("plan", `Plan ${r.id} started.`);
      if (el("msg-target").classList.contains("error")) this.forms.say("target", "");
    }
  }

  private async stopPlan(): Promise<void> {
    if (this.active === null) return;
    const id = this.active;
    await this.forms.act("plan", () => this.api.post(`/api/plans/${id}/stop`), `Stopping plan ${id} after this step…`);
    if (this.ended?.id === id) this.forms.say("plan", this.ended.text, this.ended.bad);
  }
}
