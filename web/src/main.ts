// The operator's dashboard: live images and plots from /api/ws, controls over REST, run history.
import { Api, ApiError } from "./api";
import { colorizeError } from "./colormap";
import { decodeBinary, decodeText, type ImageFrame } from "./decode";
import { TimeChart, Trajectory, axisSeries, errorWithBound } from "./plots";
import type { RunList, RunRecord, ServerMessage, StateResponse, TelemetryList, TelemetryMsg } from "./protocol.gen";
import { POSE_FIELDS, boundArray, fmt, poseArray, unitOf, velocityArray } from "./units";

function el<T extends HTMLElement = HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`missing element #${id}`);
  return e as T;
}

function num(id: string): number | undefined {
  const v = el<HTMLInputElement>(id).value.trim();
  if (v === "") return undefined;
  const n = Number(v);
  return Number.isFinite(n) ? n : Number.NaN;
}

class Dashboard {
  readonly api = new Api();
  private ws: WebSocket | null = null;
  private retryMs = 500;
  private liveRun: number | null = null;
  /// The history run on display, or null for the live view.
  private viewing: number | null = null;
  private dirty = false;
  private state: StateResponse | null = null;
  private urls: Record<string, string> = {};

  private readonly velT = new TimeChart(el("plot-vel-t"), "Joint velocity, translation", "µm/s", axisSeries(["x", "y", "z"], "µm/s"));
  private readonly velR = new TimeChart(el("plot-vel-r"), "Joint velocity, rotation", "°/s", axisSeries(["θx", "θy", "θz"], "°/s"));
  private readonly errT = new TimeChart(el("plot-err-t"), "Pose error, translation (dashed: precision bound)", "µm", errorWithBound(["x", "y", "z"], "µm", 0));
  private readonly errR = new TimeChart(el("plot-err-r"), "Pose error, rotation (dashed: precision bound)", "°", errorWithBound(["θx", "θy", "θz"], "°", 3));
  private readonly img = new TimeChart(el("plot-img"), "Image error per pixel", "grey levels", [{ label: "RMS", color: "#333" }]);
  private readonly trajXY = new Trajectory(el<HTMLCanvasElement>("traj-xy"), "x mm", "y mm");
  private readonly trajXZ = new Trajectory(el<HTMLCanvasElement>("traj-xz"), "x mm", "z mm");

  init(): void {
    this.buildMoveFields();
    el("btn-halt").addEventListener("click", () => void this.act(() => this.api.post("/api/stage/halt"), "halted"));
    el("btn-capture").addEventListener("click", () => void this.capture());
    el("btn-move").addEventListener("click", () => void this.move());
    el("btn-start").addEventListener("click", () => void this.startRun());
    el("btn-stop").addEventListener("click", () => void this.stopRun());
    el("btn-live").addEventListener("click", () => this.showLive());
    el("btn-history").addEventListener("click", () => void this.loadHistory());
    el<HTMLInputElement>("log-scale").addEventListener("change", (e) => {
      const on = (e.target as HTMLInputElement).checked;
      this.errT.setLog(on);
      this.errR.setLog(on);
    });
    el("btn-token").addEventListener("click", () => {
      el("token-bar").hidden = false;
      el<HTMLInputElement>("token").focus();
    });
    el("token-bar").addEventListener("submit", (e) => {
      e.preventDefault();
      this.api.setToken(el<HTMLInputElement>("token").value.trim() || null);
      el("token-bar").hidden = true;
      this.ws?.close();
      void this.refreshState();
      void this.loadHistory();
    });
    window.addEventListener("resize", () => [this.velT, this.velR, this.errT, this.errR, this.img].forEach((c) => c.resize()));
    const frame = (): void => {
      if (this.dirty) {
        this.dirty = false;
        [this.velT, this.velR, this.errT, this.errR, this.img].forEach((c) => c.redraw());
        this.trajXY.draw();
        this.trajXZ.draw();
      }
      requestAnimationFrame(frame);
    };
    requestAnimationFrame(frame);
    void this.refreshState();
    void this.loadHistory();
    this.connect();
    setInterval(() => void this.refreshState(), 2000);
  }

  // ---- connection ----

  private setConn(s: "connected" | "connecting" | "reconnecting" | "unauthorised"): void {
    const c = el("conn");
    c.textContent = s;
    c.className = `badge ${s}`;
  }

  private connect(): void {
    this.setConn(this.ws ? "reconnecting" : "connecting");
    const ws = new WebSocket(this.api.wsUrl(), this.api.wsProtocols());
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    ws.onopen = () => {
      this.retryMs = 500;
      this.setConn("connected");
    };
    ws.onmessage = (ev: MessageEvent) => {
      if (typeof ev.data === "string") {
        const m = decodeText(ev.data);
        if (m) this.onMessage(m);
      } else if (ev.data instanceof ArrayBuffer) {
        const f = decodeBinary(ev.data);
        if (f) void this.onImage(f);
      }
    };
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.setConn("reconnecting");
      // A refused upgrade is often a missing token: ask the REST side, which says 401.
      void this.refreshState();
      setTimeout(() => this.connect(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, 5000);
    };
  }

  private onMessage(m: ServerMessage): void {
    switch (m.type) {
      case "telemetry":
        this.onTelemetry(m);
        break;
      case "run":
        el("run-status").textContent = `run ${m.run_id}: ${m.state}${m.state === "running" ? "" : ` — ${m.detail}`}`;
        el("run-status").dataset["state"] = m.state;
        el("run-status").dataset["run"] = String(m.run_id);
        if (m.state === "running") {
          this.liveRun = m.run_id;
          if (this.viewing === null) this.clearPlots();
        } else {
          void this.loadHistory();
          void this.refreshState();
        }
        break;
      case "stage":
        if (m.pose) this.showPose(poseArray(m.pose), m.motion ?? "");
        break;
      case "lagged":
        el("note").textContent = `this view skipped ${m.skipped} messages (slow connection)`;
        break;
      case "error":
        el("note").textContent = `server: ${m.error}`;
        break;
      default:
        break;
    }
  }

  private onTelemetry(t: TelemetryMsg): void {
    if (this.viewing !== null) return;
    if (t.run_id !== this.liveRun) {
      this.liveRun = t.run_id;
      this.clearPlots();
    }
    this.pushTelemetry(t);
    el("iteration").textContent = `iteration ${t.iteration}, image error ${fmt(t.image_error_rms, "", 3)}, level ${t.level}`;
    this.dirty = true;
  }

  private pushTelemetry(t: TelemetryMsg): void {
    const v = velocityArray(t.velocity);
    const e = poseArray(t.pose_error);
    const b = boundArray(t.precision_bound);
    const x = t.iteration;
    this.velT.push(x, v.slice(0, 3));
    this.velR.push(x, v.slice(3));
    this.errT.push(x, [...e.slice(0, 3), ...b.slice(0, 3)]);
    this.errR.push(x, [...e.slice(3), ...b.slice(3)]);
    this.img.push(x, [t.image_error_rms]);
    this.trajXY.push(t.object_camera.x_mm, t.object_camera.y_mm);
    this.trajXZ.push(t.object_camera.x_mm, t.object_camera.z_mm);
  }

  private clearPlots(): void {
    [this.velT, this.velR, this.errT, this.errR, this.img].forEach((c) => c.clear());
    this.trajXY.clear();
    this.trajXZ.clear();
  }

  private setImage(id: string, url: string): void {
    const old = this.urls[id];
    if (old) URL.revokeObjectURL(old);
    this.urls[id] = url;
    el<HTMLImageElement>(id).src = url;
  }

  private async onImage(f: ImageFrame): Promise<void> {
    if (this.viewing !== null) return;
    const blob = new Blob([f.png as BlobPart], { type: "image/png" });
    if (f.kind === "current") this.setImage("img-current", URL.createObjectURL(blob));
    else if (f.kind === "desired") this.setImage("img-desired", URL.createObjectURL(blob));
    else await this.drawError(blob, f.scale);
  }

  private async drawError(blob: Blob, scale: number): Promise<void> {
    const bmp = await createImageBitmap(blob);
    const c = el<HTMLCanvasElement>("img-error");
    c.width = bmp.width;
    c.height = bmp.height;
    const g = c.getContext("2d");
    if (!g) return;
    g.drawImage(bmp, 0, 0);
    const data = g.getImageData(0, 0, c.width, c.height);
    colorizeError(data.data);
    g.putImageData(data, 0, 0);
    el("error-scale-neg").textContent = `−${fmt(scale, "", 1)}`;
    el("error-scale-pos").textContent = `+${fmt(scale, "", 1)}`;
  }

  // ---- state and controls ----

  private async refreshState(): Promise<void> {
    try {
      const s = await this.api.get<StateResponse>("/api/state");
      this.state = s;
      el("token-bar").hidden = true;
      this.showPose(poseArray(s.pose), s.motion ?? "");
      this.showLimits(s);
      this.showAccess(s.access ?? "open");
      const d = s.desired;
      el("desired-info").textContent = d
        ? `captured ${new Date(d.captured_at * 1000).toLocaleTimeString()} at (${poseArray(d.pose).map((v, i) => fmt(v, unitOf(i), 2)).join(", ")}), ${d.frames} frames`
        : "no desired image yet";
      const b = boundArray(s.precision_bound);
      el("bound").textContent = s.precision_bound ? b.map((v, i) => `${POSE_FIELDS[i]} ${fmt(v, "", 4)}`).join("  ") : "—";
      if (s.access !== "viewer") el("btn-stop").toggleAttribute("disabled", !s.run);
      if (s.run) this.liveRun = s.run.id;
    } catch (e) {
      if (e instanceof ApiError && e.status === 401) {
        el("token-bar").hidden = false;
        this.setConn("unauthorised");
      }
    }
  }

  /// A viewer's page says it is read-only and disables what the token cannot do, with the
  /// reason; HALT stays enabled (the server lets anyone who may watch the stage stop it).
  private showAccess(access: string): void {
    const viewer = access === "viewer";
    document.body.classList.toggle("read-only", viewer);
    el("access").hidden = !viewer;
    const reason = "read-only: the viewer's token cannot move the stage, capture or run";
    document.querySelectorAll<HTMLInputElement | HTMLButtonElement | HTMLSelectElement>("#controls input, #controls button, #controls select").forEach((c) => {
      if (viewer) {
        c.disabled = true;
        c.title = reason;
        c.dataset["readOnly"] = "1";
      } else if (c.dataset["readOnly"]) {
        delete c.dataset["readOnly"];
        c.title = "";
        c.disabled = c.id === "btn-stop" ? !this.state?.run : false;
      }
    });
  }

  private showPose(p: number[], motion: string): void {
    el("pose").textContent = `${p.map((v, i) => `${POSE_FIELDS[i]} ${fmt(v, "", i < 3 ? 3 : 5)}`).join("  ")} — ${motion}`;
  }

  private buildMoveFields(): void {
    const box = el("move-fields");
    POSE_FIELDS.forEach((f, i) => {
      const label = document.createElement("label");
      label.innerHTML = `<span>${f.replace(/_(um|deg)$/, "")} (${unitOf(i)})</span><input id="mv-${f}" type="number" step="any" inputmode="decimal"><small id="lim-${f}"></small>`;
      box.appendChild(label);
    });
  }

  private showLimits(s: StateResponse): void {
    if (!s.limits) return;
    const lo = poseArray(s.limits.min);
    const hi = poseArray(s.limits.max);
    POSE_FIELDS.forEach((f, i) => {
      el(`lim-${f}`).textContent = `${fmt(lo[i], "", 0)} … ${fmt(hi[i], "", 0)}`;
      const input = el<HTMLInputElement>(`mv-${f}`);
      input.min = String(lo[i]);
      input.max = String(hi[i]);
    });
  }

  private message(text: string, error = false): void {
    const m = el("message");
    m.textContent = text;
    m.className = error ? "message error" : "message";
  }

  private async act<T>(f: () => Promise<T>, ok: string): Promise<T | undefined> {
    document.querySelectorAll(".invalid").forEach((x) => x.classList.remove("invalid"));
    try {
      const r = await f();
      this.message(ok);
      void this.refreshState();
      return r;
    } catch (e) {
      if (e instanceof ApiError) {
        this.message(`${e.status}: ${e.message}`, true);
        if (e.field) document.getElementById(`mv-${e.field}`)?.classList.add("invalid");
        if (e.status === 401) el("token-bar").hidden = false;
      } else {
        this.message(String(e), true);
      }
      return undefined;
    }
  }

  private async capture(): Promise<void> {
    const body: Record<string, number> = {};
    for (const [k, id] of [["frames", "cap-frames"], ["median_window", "cap-median"], ["gaussian_sigma", "cap-gauss"]] as const) {
      const v = num(id);
      if (v !== undefined) body[k] = v;
    }
    await this.act(() => this.api.post("/api/desired", body), "desired image captured");
  }

  private async move(): Promise<void> {
    const body: Record<string, number | boolean> = { relative: el<HTMLInputElement>("mv-relative").checked };
    for (const f of POSE_FIELDS) {
      const v = num(`mv-${f}`);
      if (v !== undefined) body[f] = v;
    }
    await this.act(() => this.api.post("/api/stage/move", body), "moving");
  }

  private async startRun(): Promise<void> {
    const body: Record<string, number | string> = { method: el<HTMLSelectElement>("run-method").value };
    const fields = [
      ["lambda", "run-lambda"],
      ["mu", "run-mu"],
      ["frames", "run-frames"],
      ["median_window", "run-median"],
      ["gaussian_sigma", "run-gauss"],
      ["max_iterations", "run-maxit"],
    ] as const;
    for (const [k, id] of fields) {
      const v = num(id);
      if (v !== undefined) body[k] = v;
    }
    const r = await this.act(() => this.api.post<{ id: number }>("/api/runs", body), "run started");
    if (r) {
      this.liveRun = r.id;
      this.showLive();
      this.clearPlots();
    }
  }

  private async stopRun(): Promise<void> {
    const id = this.state?.run?.id ?? this.liveRun;
    if (id === null || id === undefined) return;
    await this.act(() => this.api.post(`/api/runs/${id}/stop`), "stopping after this step");
  }

  // ---- history ----

  private async loadHistory(): Promise<void> {
    try {
      const list = await this.api.get<RunList>("/api/runs?limit=50");
      const body = el("history-body");
      body.innerHTML = "";
      for (const r of list.runs) body.appendChild(this.historyRow(r));
    } catch {
      /* shown by refreshState */
    }
  }

  private historyRow(r: RunRecord): HTMLTableRowElement {
    const tr = document.createElement("tr");
    tr.dataset["run"] = String(r.id);
    const e = poseArray(r.final_error);
    const cells = [
      String(r.id),
      new Date(r.created_at * 1000).toLocaleString(),
      r.method,
      r.state,
      String(r.iterations),
      r.final_error ? e.map((v, i) => fmt(v, unitOf(i), i < 3 ? 3 : 4)).join(", ") : "—",
    ];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    tr.addEventListener("click", () => void this.viewRun(r.id));
    return tr;
  }

  private async viewRun(id: number): Promise<void> {
    const t = await this.act(() => this.api.get<TelemetryList>(`/api/runs/${id}/telemetry.json`), `showing run ${id}`);
    if (!t) return;
    const run = await this.api.get<RunRecord>(`/api/runs/${id}`);
    this.viewing = id;
    this.clearPlots();
    for (const m of t.telemetry) if (m.type === "telemetry") this.pushTelemetry(m);
    this.dirty = true;
    el("view-title").textContent = `Run ${id} (${run.method}): ${run.state} after ${run.iterations} iterations — ${run.detail ?? ""}`;
    el("btn-live").hidden = false;
    for (const k of ["desired", "initial", "final"] as const) {
      try {
        this.setImage(k === "initial" ? "img-current" : k === "final" ? "img-final" : "img-desired", await this.api.blobUrl(`/api/runs/${id}/images/${k}.png`));
      } catch {
        /* a run that failed early may lack an image */
      }
    }
    el("run-images").hidden = false;
    const csv = el<HTMLAnchorElement>("dl-csv");
    csv.href = await this.api.blobUrl(`/api/runs/${id}/telemetry.csv`);
    csv.download = `run-${id}-telemetry.csv`;
    const js = el<HTMLAnchorElement>("dl-json");
    js.href = await this.api.blobUrl(`/api/runs/${id}/telemetry.json`);
    js.download = `run-${id}-telemetry.json`;
    el("downloads").hidden = false;
  }

  private showLive(): void {
    this.viewing = null;
    el("view-title").textContent = "Live";
    el("btn-live").hidden = true;
    el("downloads").hidden = true;
    el("run-images").hidden = true;
    this.clearPlots();
  }
}

new Dashboard().init();
