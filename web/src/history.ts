// The run history: the table of runs (newest first, "Older runs" pages back), filtered by
// method, outcome and dates, with runs ticked for comparison; and one past run on display in
// place of the live view: its plots, its images captioned as the run's, its desired pose and
// bound, its downloads. `filterQuery` is pure (unit-tested).
import { showCalibration } from "./calibration";
import { type Api, ApiError } from "./api";
import { el } from "./dom";
import { boundLine, humanize, partsLine } from "./forms";
import { magnitudeLine, positionLine } from "./format";
import type { RunList, RunRecord, TelemetryList, TelemetryMsg } from "./protocol.gen";
import { poseArray } from "./units";

/// The history's filter as the form says it: method, outcome, and the days from and to
/// (local dates, the last day included).
export interface Filter {
  method: string;
  state: string;
  since: string;
  until: string;
}

function readFilter(): Filter {
  const v = (id: string): string => el<HTMLInputElement | HTMLSelectElement>(id).value;
  return { method: v("flt-method"), state: v("flt-state"), since: v("flt-since"), until: v("flt-until") };
}

/// The query of a filter: `&method=..&state=..&since=..&until=..` (Unix seconds of local
/// midnights; "to" a date means up to the end of that day), only what is set.
export function filterQuery(f: Filter): string {
  const day = (d: string, plus: number): number | null => {
    const m = /^(\d{4})-(\d{2})-(\d{2})$/.exec(d);
    return m ? new Date(Number(m[1]), Number(m[2]) - 1, Number(m[3]) + plus).getTime() / 1000 : null;
  };
  const parts: string[] = [];
  if (f.method) parts.push(`method=${encodeURIComponent(f.method)}`);
  if (f.state) parts.push(`state=${encodeURIComponent(f.state)}`);
  const since = day(f.since, 0);
  const until = day(f.until, 1);
  if (since !== null) parts.push(`since=${since}`);
  if (until !== null) parts.push(`until=${until}`);
  return parts.map((p) => `&${p}`).join("");
}

/// What the history needs of the page.
export interface HistoryHost {
  /// The active run's id, if one is running.
  activeRun(): number | undefined;
  showLive(): void;
  /// Replaces the plots with these iterations.
  plot(t: TelemetryMsg[]): void;
  setImage(id: string, url: string): void;
}

export class History {
  /// The past run on display, or null for the live view.
  viewing: number | null = null;
  /// Its record (what an exported sheet is headed with).
  shown: RunRecord | null = null;
  /// The runs ticked for comparison (kept across pages and filters).
  readonly picked = new Set<number>();
  private nextBefore: number | null = null;

  constructor(
    private readonly api: Api,
    private readonly host: HistoryHost,
  ) {
    for (const id of ["flt-method", "flt-state", "flt-since", "flt-until"]) el(id).addEventListener("change", () => void this.load());
  }

  /// The newest runs that pass the filter; `older` pages back through the rest.
  async load(older = false): Promise<void> {
    try {
      const q = older && this.nextBefore !== null ? `&before=${this.nextBefore}` : "";
      const list = await this.api.get<RunList>(`/api/runs?limit=50${q}${filterQuery(readFilter())}`);
      const body = el("history-body");
      if (!older) body.innerHTML = "";
      for (const r of list.runs) body.appendChild(this.row(r));
      el("history-empty").hidden = body.children.length > 0;
      this.onPicked();
      this.nextBefore = list.next_before ?? null;
      el("btn-older").hidden = this.nextBefore === null;
      this.markViewed();
    } catch {
      /* shown by the state read (401, unreachable) */
    }
  }

  private row(r: RunRecord): HTMLTableRowElement {
    const tr = document.createElement("tr");
    tr.dataset["run"] = String(r.id);
    tr.tabIndex = 0;
    tr.title = `Show run ${r.id} (Enter)`;
    const cells = [
      String(r.id),
      r.state,
      String(r.iterations),
      r.method,
      new Date(r.created_at * 1000).toLocaleString(),
      r.final_error ? magnitudeLine(poseArray(r.final_error)) : "—",
    ];
    const pick = document.createElement("input");
    pick.type = "checkbox";
    pick.className = "pick";
    pick.dataset["run"] = String(r.id);
    pick.setAttribute("aria-label", `compare run ${r.id}`);
    pick.checked = this.picked.has(r.id);
    pick.addEventListener("click", (e) => e.stopPropagation());
    pick.addEventListener("change", () => {
      if (pick.checked) this.picked.add(r.id);
      else this.picked.delete(r.id);
      this.onPicked();
    });
    const first = document.createElement("td");
    first.appendChild(pick);
    tr.appendChild(first);
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    tr.addEventListener("click", () => void this.view(r.id));
    tr.addEventListener("keydown", (e) => {
      if (e.key === "Enter" || e.key === " ") {
        e.preventDefault();
        void this.view(r.id);
      }
    });
    return tr;
  }

  private onPicked(): void {
    const b = el<HTMLButtonElement>("btn-compare");
    b.disabled = this.picked.size < 2;
    b.textContent = this.picked.size < 2 ? "Compare ticked runs" : `Compare ${this.picked.size} runs`;
  }

  private markViewed(): void {
    document.querySelectorAll<HTMLElement>("#history-body tr").forEach((tr) => {
      const on = this.viewing !== null && tr.dataset["run"] === String(this.viewing);
      tr.classList.toggle("selected", on);
      tr.setAttribute("aria-selected", String(on));
    });
  }

  /// One run from the history in place of the live view; the view scrolls to it. The active
  /// run opens the live view.
  async view(id: number): Promise<void> {
    if (this.host.activeRun() === id) {
      this.host.showLive();
      el("plots").scrollIntoView({ block: "start" });
      return;
    }
    let t: TelemetryList;
    try {
      t = await this.api.get<TelemetryList>(`/api/runs/${id}/telemetry.json`);
    } catch (e) {
      el("view-title").textContent = `Run ${id} cannot be shown: ${e instanceof ApiError ? humanize(e) : String(e)}`;
      return;
    }
    const run = t.run ?? (await this.api.get<RunRecord>(`/api/runs/${id}`));
    this.viewing = id;
    this.shown = run;
    this.host.plot(t.telemetry.filter((m): m is TelemetryMsg & { type: "telemetry" } => m.type === "telemetry"));
    this.markViewed();
    el("plots").scrollIntoView({ block: "start" });
    if (run.method === "calibration") {
      // A calibration's record: its result in the calibration panel, its start images here.
      el("view-title").textContent = `Calibration ${id}: ${run.state} — ${run.detail ?? ""}`;
      if (run.result) showCalibration(run.result);
    } else {
      el("view-title").textContent = `Run ${id} (${run.method}): ${run.state} after ${run.iterations} iterations — ${run.detail ?? ""}`;
    }
    el("btn-live").hidden = false;
    el("images-title").textContent = `Images of run ${id}`;
    el("cap-current").textContent = `initial (run ${id})`;
    el("cap-desired").textContent = `desired (run ${id})`;
    // The error image is live only: not shown beside a past run's images.
    el("fig-error").hidden = true;
    el("desired-info").textContent = run.desired_pose ? `run ${id}'s, at (${positionLine(poseArray(run.desired_pose))})` : "—";
    // The run's own evidence on its bound (the spread of its last corrections).
    const check = run.end_check ? ` — ${run.end_check.detail}` : "";
    el("bound").textContent = run.precision_bound ? `run ${id}'s: ${boundLine(run.precision_bound)}${check}` : "—";
    el("bound").classList.toggle("error", run.end_check?.verdict === "optimistic");
    el("bound-parts").textContent = partsLine(run.bound_parts);
    el("run-images").hidden = true;
    for (const k of ["desired", "initial", "final"] as const) {
      try {
        this.host.setImage(k === "initial" ? "img-current" : k === "final" ? "img-final" : "img-desired", await this.api.blobUrl(`/api/runs/${id}/images/${k}.png`));
        if (k === "final") el("run-images").hidden = false;
      } catch {
        /* a run that failed early may lack an image: its figure stays hidden */
      }
    }
    const csv = el<HTMLAnchorElement>("dl-csv");
    csv.href = await this.api.blobUrl(`/api/runs/${id}/telemetry.csv`);
    csv.download = `run-${id}-telemetry.csv`;
    const js = el<HTMLAnchorElement>("dl-json");
    js.href = await this.api.blobUrl(`/api/runs/${id}/telemetry.json`);
    js.download = `run-${id}.json`;
    el("downloads").hidden = false;
  }

  /// Back to the live view's titles and captions.
  leave(): void {
    this.viewing = null;
    this.shown = null;
    el("view-title").textContent = "Live";
    el("btn-live").hidden = true;
    el("downloads").hidden = true;
    el("run-images").hidden = true;
    el("images-title").textContent = "Images (live)";
    el("cap-current").textContent = "current";
    el("cap-desired").textContent = "desired";
    el("fig-error").hidden = false;
    el("bound").classList.remove("error");
    this.markViewed();
  }
}
