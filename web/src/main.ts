// The operator's dashboard: live images and plots from /api/ws, controls over REST, run history.
import { Api, ApiError } from "./api";
import { colorizeError } from "./colormap";
import { decodeBinary, decodeText, type ImageFrame } from "./decode";
import { TimeChart, Trajectory, axisSeries, errorWithBound } from "./plots";
import type { PoseUmDeg, RunList, RunRecord, ServerMessage, StateResponse, TelemetryList, TelemetryMsg } from "./protocol.gen";
import { type FieldError, type FieldSpec, localeDecimal, medianRule, readFields } from "./numbers";
import { POSE_FIELDS, boundArray, fmt, poseArray, unitOf, velocityArray } from "./units";

function el<T extends HTMLElement = HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`missing element #${id}`);
  return e as T;
}

/// The forms the operator fills, each field's request key, label and rule.
type Section = "capture" | "move" | "run" | "halt";
const AXIS_LABELS = ["x (µm)", "y (µm)", "z (µm)", "θx (°)", "θy (°)", "θz (°)"];
const FORMS: Record<Exclude<Section, "halt">, FieldSpec[]> = {
  capture: [
    { id: "cap-frames", key: "frames", label: "Desired image: frames", integer: true, min: 1, max: 1000 },
    { id: "cap-median", key: "median_window", label: "Desired image: median window", integer: true, check: medianRule },
    { id: "cap-gauss", key: "gaussian_sigma", label: "Desired image: Gaussian σ", min: 0, max: 10 },
  ],
  move: POSE_FIELDS.map((f, i) => ({ id: `mv-${f}`, key: f, label: `Stage ${AXIS_LABELS[i]}` })),
  run: [
    { id: "run-lambda", key: "lambda", label: "Run: λ", min: Number.MIN_VALUE, max: 100 },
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
    if (/halted/.test(m)) return "Halted by the operator before this finished. Send it again if you still want it.";
    return m.charAt(0).toUpperCase() + m.slice(1);
  }
  if (e.status === 412) return "Capture a desired image first.";
  if (e.status === 422 || e.status === 400) {
    if (/expected (u32|u64|usize|i64|an? (non-negative )?integer)|whole|fraction|non-negative integer/.test(m)) return `${who}must be a whole number.`;
    if (/invalid type/.test(m)) return `${who}must be a number.`;
    return `${who}${m.replace(/ at line \d+ column \d+$/, "")}.`.replace(/\.\.$/, ".");
  }
  if (e.status === 507) return `No room for the run's records: ${m}.`;
  if (e.status >= 500) return `The lab could not do it: ${m}.`;
  return m;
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
  private readonly decimal = localeDecimal(typeof navigator !== "undefined" ? navigator.language : undefined);
  /// The last iteration plotted of the live run (backfill and stream meet there without a gap
  /// or a duplicate); messages that arrive during a backfill wait in `pending`.
  private lastIteration = 0;
  private backfilling: number | null = null;
  private pending: TelemetryMsg[] = [];
  /// The form sent the current motion (its targets are not stale).
  private formMotion = false;
  private lastMotion = "";
  private firstState = true;
  /// The operator opened the token prompt to switch tokens.
  private switchingToken = false;

  private readonly velT = new TimeChart(el("plot-vel-t"), "Joint velocity, translation", "velocity (µm/s)", axisSeries(["x", "y", "z"], "µm/s"));
  private readonly velR = new TimeChart(el("plot-vel-r"), "Joint velocity, rotation", "angular velocity (°/s)", axisSeries(["θx", "θy", "θz"], "°/s"));
  // On the log scale an exact zero is drawn at the stage's resolution: 1 nm, 1 µrad.
  private readonly errT = new TimeChart(el("plot-err-t"), "Pose error, translation (dashed: precision bound)", "error (µm)", errorWithBound(["x", "y", "z"], "µm", 1e-3));
  private readonly errR = new TimeChart(el("plot-err-r"), "Pose error, rotation (dashed: precision bound)", "angle error (°)", errorWithBound(["θx", "θy", "θz"], "°", 1e-6 * (180 / Math.PI)));
  private readonly img = new TimeChart(el("plot-img"), "Image error per pixel", "RMS (grey levels)", [{ label: "RMS (grey levels)", color: "#333" }]);
  private readonly trajXY = new Trajectory(el<HTMLCanvasElement>("traj-xy"), "x (mm)", "y (mm)");
  private readonly trajXZ = new Trajectory(el<HTMLCanvasElement>("traj-xz"), "x (mm)", "z (mm)");

  init(): void {
    this.buildMoveFields();
    el("btn-halt").addEventListener("click", () => void this.halt());
    // Enter in a field submits its form; nothing is sent unless every field parses.
    el("form-capture").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.capture();
    });
    el("form-move").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.move();
    });
    el("form-run").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.startRun();
    });
    el("btn-stop").addEventListener("click", () => void this.stopRun());
    el("btn-fill-current").addEventListener("click", () => this.fillMove(this.state?.pose, "the current pose"));
    el("btn-fill-desired").addEventListener("click", () => this.fillMove(this.state?.desired?.pose, "the desired image's pose"));
    document.addEventListener("keydown", (e) => {
      // Escape halts from anywhere on the page (except while typing a token).
      if (e.key === "Escape" && (e.target as HTMLElement | null)?.id !== "token") void this.halt();
    });
    el("btn-live").addEventListener("click", () => this.showLive());
    el("btn-history").addEventListener("click", () => void this.loadHistory());
    el("btn-older").addEventListener("click", () => void this.loadHistory(true));
    el<HTMLInputElement>("log-scale").addEventListener("change", (e) => {
      const on = (e.target as HTMLInputElement).checked;
      this.errT.setLog(on);
      this.errR.setLog(on);
    });
    for (const id of ["btn-token", "btn-change-token"]) {
      el(id).addEventListener("click", () => {
        this.switchingToken = true;
        el("token-bar").hidden = false;
        el<HTMLInputElement>("token").focus();
      });
    }
    el("token-bar").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.useToken(el<HTMLInputElement>("token").value.trim());
    });
    window.addEventListener("resize", () => {
      [this.velT, this.velR, this.errT, this.errR, this.img].forEach((c) => c.resize());
      this.dirty = true;
    });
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
    // Axes and frames before the first run.
    this.trajXY.draw();
    this.trajXZ.draw();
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
          el("iteration").textContent = "";
          if (this.liveRun !== m.run_id) {
            this.liveRun = m.run_id;
            this.lastIteration = 0;
            if (this.viewing === null) this.clearPlots();
          }
          this.staleMove("a run moves the stage");
        } else {
          // The run's messages stop being true: say how it ended instead.
          const bad = ["failed", "diverged", "interrupted"].includes(m.state);
          this.say("run", `Run ${m.run_id} ${m.state}: ${m.detail}`, bad);
          this.staleMove("the run moved the stage");
          void this.loadHistory();
          void this.refreshState();
        }
        break;
      case "stage":
        if (m.pose) this.showPose(poseArray(m.pose), m.motion ?? "");
        this.onMotion(m.motion ?? "");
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
    el("iteration").textContent = `iteration ${t.iteration}, image error ${fmt(t.image_error_rms, "", 3)} grey levels, level ${t.level}`;
    if (this.viewing !== null) return;
    if (t.run_id !== this.liveRun) {
      this.liveRun = t.run_id;
      this.lastIteration = 0;
      this.clearPlots();
    }
    if (this.backfilling === t.run_id) {
      this.pending.push(t);
      return;
    }
    if (t.iteration <= this.lastIteration) return;
    this.pushTelemetry(t);
    this.lastIteration = t.iteration;
    this.dirty = true;
  }

  /// A page that joins a run late (a reload, a monitor opened mid-run) plots it from its start:
  /// the recorded telemetry first, then the stream from the next iteration on.
  private async backfill(id: number): Promise<void> {
    if (this.backfilling === id) return;
    this.backfilling = id;
    this.pending = [];
    try {
      const t = await this.api.get<TelemetryList>(`/api/runs/${id}/telemetry.json`);
      if (this.viewing !== null || this.liveRun !== id) return;
      this.clearPlots();
      this.lastIteration = 0;
      for (const m of t.telemetry) {
        if (m.type === "telemetry" && m.iteration > this.lastIteration) {
          this.pushTelemetry(m);
          this.lastIteration = m.iteration;
        }
      }
    } catch {
      /* the stream goes on; the gap stays */
    } finally {
      this.backfilling = null;
      for (const m of this.pending) this.onTelemetry(m);
      this.pending = [];
      this.dirty = true;
    }
  }

  /// The Move fields' targets are stale after a motion the form did not send (a run, a halt,
  /// another client): they are cleared, and the form says why, so that "relative" cannot move
  /// the stage again by the old amount.
  private staleMove(why: string): void {
    let had = false;
    for (const f of POSE_FIELDS) {
      const i = el<HTMLInputElement>(`mv-${f}`);
      if (i.value.trim() !== "") had = true;
      i.value = "";
      i.classList.remove("invalid");
    }
    this.formMotion = false;
    if (had) this.say("move", `Targets cleared: ${why}. Fill them again, or use Current pose / Desired pose.`);
  }

  private onMotion(motion: string): void {
    if (motion === this.lastMotion) return;
    const was = this.lastMotion;
    this.lastMotion = motion;
    if (motion === "moving" && !this.formMotion && was !== "") this.staleMove("the stage moved by other means");
    if (motion === "stopped" && this.formMotion) {
      this.formMotion = false;
      const m = el("msg-move");
      if (m.textContent === "Moving…") this.say("move", "At the target.");
    }
  }

  private fillMove(p: PoseUmDeg | null | undefined, what: string): void {
    if (!p) {
      this.say("move", what === "the current pose" ? "The stage's pose is not known yet." : "No desired image yet.", true);
      return;
    }
    const a = poseArray(p);
    POSE_FIELDS.forEach((f, i) => {
      el<HTMLInputElement>(`mv-${f}`).value = String(Number(a[i]!.toFixed(i < 3 ? 3 : 5)));
    });
    el<HTMLInputElement>("mv-relative").checked = false;
    this.say("move", `Filled in with ${what} (absolute).`);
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
      // A prompt the server caused (401) goes once the state reads; one the operator opened
      // to switch tokens stays until a token is used.
      if (!this.switchingToken) el("token-bar").hidden = true;
      el("btn-change-token").hidden = !this.api.token;
      this.showPose(poseArray(s.pose), s.motion ?? "");
      this.showLimits(s);
      this.showAccess(s.access ?? "open");
      this.showRunHeader(s);
      const d = s.desired;
      if (this.viewing === null) {
        el("desired-info").textContent = d
          ? `captured ${new Date(d.captured_at * 1000).toLocaleTimeString()} at (${poseLine(poseArray(d.pose))}), ${d.frames} frames`
          : "no desired image yet";
        el("bound").textContent = s.precision_bound ? boundLine(s.precision_bound) : "—";
      }
      if (s.access !== "viewer") el("btn-stop").toggleAttribute("disabled", !s.run);
      if (s.run && this.viewing === null && (this.liveRun !== s.run.id || this.firstState)) {
        this.liveRun = s.run.id;
        void this.backfill(s.run.id);
      }
      if (s.run && this.firstState) el<HTMLSelectElement>("run-method").value = s.run.method;
      this.firstState = false;
    } catch (e) {
      if (e instanceof ApiError && e.status === 401) {
        el("token-bar").hidden = false;
        this.setConn("unauthorised");
      }
    }
  }

  /// The header tells the truth after a reload: the active run with its method and iteration,
  /// else how the last one ended.
  private showRunHeader(s: StateResponse): void {
    const rs = el("run-status");
    if (s.run) {
      rs.textContent = `run ${s.run.id} (${s.run.method}): ${s.run.state}`;
      rs.dataset["state"] = s.run.state;
      rs.dataset["run"] = String(s.run.id);
      if (!el("iteration").textContent) el("iteration").textContent = `iteration ${s.run.iteration}`;
    } else if (s.last_run) {
      rs.textContent = `last run ${s.last_run.id} (${s.last_run.method}): ${s.last_run.state}`;
      rs.dataset["state"] = s.last_run.state;
      rs.dataset["run"] = String(s.last_run.id);
      el("iteration").textContent = `after ${s.last_run.iteration} iterations`;
    } else {
      rs.textContent = "no run yet";
      el("iteration").textContent = "";
    }
  }

  /// Checks a token before keeping it: a wrong one is said to be wrong and not saved.
  private async useToken(t: string): Promise<void> {
    const msg = el("msg-token");
    msg.textContent = "";
    if (!t) {
      msg.textContent = "Enter a token.";
      return;
    }
    const probe = new Api();
    probe.token = t;
    try {
      await probe.get<StateResponse>("/api/state");
    } catch (e) {
      msg.textContent = e instanceof ApiError && e.status === 401 ? "Wrong token: not saved." : `Cannot check the token: ${String(e)}`;
      el<HTMLInputElement>("token").select();
      return;
    }
    this.api.setToken(t);
    this.switchingToken = false;
    el<HTMLInputElement>("token").value = "";
    el("token-bar").hidden = true;
    this.ws?.close();
    await this.refreshState();
    void this.loadHistory();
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
        if (c.dataset["readOnly"] === undefined) c.dataset["title"] = c.title;
        c.disabled = true;
        c.title = reason;
        c.dataset["readOnly"] = "1";
      } else if (c.dataset["readOnly"]) {
        delete c.dataset["readOnly"];
        c.title = c.dataset["title"] ?? "";
        c.disabled = c.id === "btn-stop" ? !this.state?.run : false;
      }
    });
  }

  private showPose(p: number[], motion: string): void {
    const axes = p.map((v, i) => `${AXIS_LABELS[i]!.split(" ")[0]} ${v.toFixed(i < 3 ? 3 : 5)}${i < 3 ? " µm" : "°"}`);
    el("pose").textContent = `${axes.join(", ")} — ${motion}`;
  }


  private buildMoveFields(): void {
    const box = el("move-fields");
    POSE_FIELDS.forEach((f, i) => {
      const label = document.createElement("label");
      label.innerHTML = `<span>${AXIS_LABELS[i]}</span><input id="mv-${f}" type="text" inputmode="decimal" autocomplete="off"><small id="lim-${f}"></small>`;
      box.appendChild(label);
    });
  }

  private showLimits(s: StateResponse): void {
    if (!s.limits) return;
    const lo = poseArray(s.limits.min);
    const hi = poseArray(s.limits.max);
    POSE_FIELDS.forEach((f, i) => {
      el(`lim-${f}`).textContent = `${fmt(lo[i], "", 0)} … ${fmt(hi[i], "", 0)}`;
    });
  }

  /// A message beside the form that caused it; it is replaced when it stops being true.
  private say(section: Section, text: string, error = false): void {
    const m = el(`msg-${section}`);
    m.textContent = text;
    m.className = section === "halt" ? `status${error ? " error" : ""}` : `msg${error ? " error" : ""}`;
  }

  /// Reads a form: the body, or nothing sent and every bad field outlined and named.
  private read(section: Exclude<Section, "halt">): Record<string, number> | null {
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

  private async act<T>(section: Section, f: () => Promise<T>, ok: string): Promise<T | undefined> {
    this.say(section, "");
    try {
      const r = await f();
      this.say(section, ok);
      void this.refreshState();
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

  private async halt(): Promise<void> {
    await this.act("halt", () => this.api.post("/api/stage/halt"), "halted");
    this.staleMove("the stage was halted");
  }

  private async capture(): Promise<void> {
    const body = this.read("capture");
    if (body) await this.act("capture", () => this.api.post("/api/desired", body), "Desired image captured.");
  }

  private async move(): Promise<void> {
    const fields = this.read("move");
    if (!fields) return;
    const relative = el<HTMLInputElement>("mv-relative").checked;
    if (Object.keys(fields).length === 0) {
      this.say("move", "Nothing sent: fill in at least one axis (or use Current pose / Desired pose).", true);
      return;
    }
    this.formMotion = true;
    const r = await this.act("move", () => this.api.post("/api/stage/move", { ...fields, relative }), "Moving…");
    if (!r) this.formMotion = false;
  }

  private async startRun(): Promise<void> {
    const fields = this.read("run");
    if (!fields) return;
    const body = { method: el<HTMLSelectElement>("run-method").value, ...fields };
    const r = await this.act("run", () => this.api.post<{ id: number }>("/api/runs", body), "Run started.");
    if (r) {
      this.say("run", `Run ${r.id} started.`);
      this.liveRun = r.id;
      this.lastIteration = 0;
      el("iteration").textContent = "";
      this.showLive();
    }
  }

  private async stopRun(): Promise<void> {
    const id = this.state?.run?.id ?? this.liveRun;
    if (id === null || id === undefined) return;
    await this.act("run", () => this.api.post(`/api/runs/${id}/stop`), `Stopping run ${id} after this step…`);
  }

  // ---- history ----

  private nextBefore: number | null = null;

  /// The newest runs; "Older runs" pages back through the rest.
  private async loadHistory(older = false): Promise<void> {
    try {
      const q = older && this.nextBefore !== null ? `&before=${this.nextBefore}` : "";
      const list = await this.api.get<RunList>(`/api/runs?limit=50${q}`);
      const body = el("history-body");
      if (!older) body.innerHTML = "";
      for (const r of list.runs) body.appendChild(this.historyRow(r));
      this.nextBefore = list.next_before ?? null;
      el("btn-older").hidden = this.nextBefore === null;
      this.markViewed();
    } catch {
      /* shown by refreshState */
    }
  }

  private historyRow(r: RunRecord): HTMLTableRowElement {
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
      r.final_error ? poseLine(poseArray(r.final_error)) : "—",
    ];
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    tr.addEventListener("click", () => void this.viewRun(r.id));
    tr.addEventListener("keydown", (e) => {
      if (e.key === "Enter" || e.key === " ") {
        e.preventDefault();
        void this.viewRun(r.id);
      }
    });
    return tr;
  }

  private markViewed(): void {
    document.querySelectorAll<HTMLElement>("#history-body tr").forEach((tr) => {
      const on = this.viewing !== null && tr.dataset["run"] === String(this.viewing);
      tr.classList.toggle("selected", on);
      tr.setAttribute("aria-selected", String(on));
    });
  }

  /// One run from the history: its plots, its images (captioned as the run's), its desired pose
  /// and bound, its downloads; the view scrolls to it. The live run opens the live view.
  private async viewRun(id: number): Promise<void> {
    if (this.state?.run?.id === id) {
      this.showLive();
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
    this.clearPlots();
    for (const m of t.telemetry) if (m.type === "telemetry") this.pushTelemetry(m);
    this.dirty = true;
    this.markViewed();
    el("plots").scrollIntoView({ block: "start" });
    el("view-title").textContent = `Run ${id} (${run.method}): ${run.state} after ${run.iterations} iterations — ${run.detail ?? ""}`;
    el("btn-live").hidden = false;
    el("images-title").textContent = `Images of run ${id}`;
    el("cap-current").textContent = `initial (run ${id})`;
    el("cap-desired").textContent = `desired (run ${id})`;
    // The error image is live only: not shown beside a past run's images.
    el("fig-error").hidden = true;
    el("desired-info").textContent = run.desired_pose ? `run ${id}'s, at (${poseLine(poseArray(run.desired_pose))})` : "—";
    el("bound").textContent = run.precision_bound ? `run ${id}'s: ${boundLine(run.precision_bound)}` : "—";
    el("run-images").hidden = true;
    for (const k of ["desired", "initial", "final"] as const) {
      try {
        this.setImage(k === "initial" ? "img-current" : k === "final" ? "img-final" : "img-desired", await this.api.blobUrl(`/api/runs/${id}/images/${k}.png`));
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

  /// Back to live: the active run's plots from its start (not an empty chart), live captions.
  private showLive(): void {
    this.viewing = null;
    el("view-title").textContent = "Live";
    el("btn-live").hidden = true;
    el("downloads").hidden = true;
    el("run-images").hidden = true;
    el("images-title").textContent = "Images (live)";
    el("cap-current").textContent = "current";
    el("cap-desired").textContent = "desired";
    el("fig-error").hidden = false;
    this.markViewed();
    this.clearPlots();
    this.lastIteration = 0;
    void this.refreshState();
    const id = this.state?.run?.id ?? this.liveRun;
    if (id !== null && id !== undefined) void this.backfill(id);
  }
}

/// Six axes on one line, one number format for all (never `4.01e-4` beside `0.00149`).
export function poseLine(a: number[]): string {
  const finite = a.filter((v) => Number.isFinite(v) && v !== 0).map(Math.abs);
  const sci = finite.some((v) => v < 1e-3 || v >= 1e6);
  return a
    .map((v, i) => {
      const n = !Number.isFinite(v) ? "—" : sci ? v.toExponential(2) : v.toFixed(i < 3 ? 3 : 4);
      return `${AXIS_LABELS[i]!.split(" ")[0]} ${n}${i < 3 ? " µm" : "°"}`;
    })
    .join(", ");
}

export function boundLine(b: StateResponse["precision_bound"]): string {
  return poseLine(boundArray(b));
}

new Dashboard().init();
