// The operator's dashboard: live images and plots from /api/ws, controls over REST, run history.
//
// What lives where: this file joins the page (connection, messages, live plots and images,
// state, token); `forms` reads the forms and says what requests did; `moveform` the Move form;
// `history` the runs and a past run on display; `plots` the charts; `access` a viewer's page;
// `controller`, `calibration`, `noisemap`, `targets` (targets and plans), `compare` (ticked
// runs overlaid) their panels; `inspector` any image at full resolution; `export` SVG and PNG.
import { showBusy } from "./busy";
import { showCalibration } from "./calibration";
import { showAccess } from "./access";
import { showController } from "./controller";
import { Api, ApiError } from "./api";
import { Alarm, type RunView, pageTitle, runAlarm } from "./attention";
import { colorizeError } from "./colormap";
import { decodeBinary, decodeText, type ImageFrame } from "./decode";
import { wireHalt } from "./halt";
import { el, trackHeaderHeight } from "./dom";
import { AXIS_LABELS, Forms, boundLine, partsLine, referenceLine, showPose } from "./forms";
import { Compare } from "./compare";
import { Exporter, figureCaption } from "./export";
import { Inspector } from "./inspector";
import { NoiseMap } from "./noisemap";
import { Targets } from "./targets";
import { History } from "./history";
import { MoveForm } from "./moveform";
import { localeDecimal } from "./numbers";
import { TimeChart, Trajectory, axisSeries, errorWithBound } from "./plots";
import type { CalibrationInfo, CalibrationRevert, Created, ServerMessage, StateResponse, TelemetryList, TelemetryMsg } from "./protocol.gen";
import { sig } from "./format";
import { boundArray, poseArray, velocityArray } from "./units";
import { TimingStrip } from "./timing";

class Dashboard {
  readonly api = new Api();
  private readonly forms = new Forms(localeDecimal(typeof navigator !== "undefined" ? navigator.language : undefined), () => void this.refreshState());
  private readonly noise = new NoiseMap(this.api, this.forms);
  private readonly targets = new Targets(this.api, this.forms);
  private readonly compare = new Compare(this.api, () => [...this.history.picked]);
  readonly inspector = new Inspector(() => this.state?.noise);
  private readonly moveForm = new MoveForm(this.api, this.forms);
  private readonly timing = new TimingStrip(document.getElementById("timing-strip") as unknown as SVGSVGElement, el("timing-line"));
  private readonly history = new History(this.api, {
    activeRun: () => this.state?.run?.id,
    showLive: () => this.showLive(),
    plot: (t) => {
      this.clearPlots();
      for (const m of t) this.pushTelemetry(m);
      this.dirty = true;
    },
    setImage: (id, url) => this.setImage(id, url),
  });
  private ws: WebSocket | null = null;
  private retryMs = 500;
  private liveRun: number | null = null;
  /// The last run end said beside the Run form (the stop's own answer must not cover it).
  private endSaid: { id: number; text: string; bad: boolean } | null = null;
  private dirty = false;
  /// Run and plan events received (see refreshState).
  private lifecycleEvents = 0;
  private state: StateResponse | null = null;
  private urls: Record<string, string> = {};
  /// The last iteration plotted of the live run (backfill and stream meet there without a gap
  /// or a duplicate); messages that arrive during a backfill wait in `pending`.
  private lastIteration = 0;
  private backfilling: number | null = null;
  /// Iterations plotted of the live run.
  private plotted = 0;
  private pending: TelemetryMsg[] = [];
  private firstState = true;
  /// The operator opened the token prompt to switch tokens.
  private switchingToken = false;
  /// What the page title says (attention.ts): the connection and the run in view.
  private conn = "connecting";
  private titleRun: RunView | null = null;
  private wasConnected = false;
  private readonly alarm = new Alarm(el("alarm"), el("alarm-text"), el("alarm-ack"), window.localStorage);

  private readonly velT = new TimeChart(el("plot-vel-t"), "Joint velocity, translation", "velocity (µm/s)", axisSeries(["x", "y", "z"], "µm/s"));
  private readonly velR = new TimeChart(el("plot-vel-r"), "Joint velocity, rotation", "angular velocity (°/s)", axisSeries(["θx", "θy", "θz"], "°/s"));
  // On the log scale an exact zero is drawn at the stage's resolution: 1 nm, 1 µrad.
  private readonly errT = new TimeChart(el("plot-err-t"), "Pose error, translation (dashed: precision bound)", "error (µm)", errorWithBound(["x", "y", "z"], "µm", 1e-3));
  private readonly errR = new TimeChart(el("plot-err-r"), "Pose error, rotation (dashed: precision bound)", "angle error (°)", errorWithBound(["θx", "θy", "θz"], "°", 1e-6 * (180 / Math.PI)));
  private readonly img = new TimeChart(el("plot-img"), "Image error per pixel", "RMS (grey levels)", [{ label: "RMS (grey levels)", color: "#333" }]);
  // The object's trajectory in three projections: x-y, x-z, y-z.
  private readonly traj = ([["x", "y"], ["x", "z"], ["y", "z"]] as const).map(([a, b]) => new Trajectory(el<HTMLCanvasElement>(`traj-${a}${b}`), a, b));

  init(): void {
    this.moveForm.build();
    const charts = (): [string, TimeChart][] => [["plot-vel-t", this.velT], ["plot-vel-r", this.velR], ["plot-err-t", this.errT], ["plot-err-r", this.errR], ["plot-img", this.img]];
    new Exporter({
      charts: () => charts().map(([id, c]) => ({ id, figure: c.figure() })),
      trajectories: () => this.traj.map((t) => t.figure()),
      name: () => (this.history.viewing === null ? "live" : `run-${this.history.viewing}`),
      caption: () => figureCaption(this.history.shown, this.state?.run ?? this.state?.last_run),
    });
    wireHalt(() => void this.halt());
    trackHeaderHeight();
    // Enter in a field submits its form; nothing is sent unless every field parses.
    const submit = (id: string, f: () => Promise<void>): void =>
      el(id).addEventListener("submit", (e) => (e.preventDefault(), void f()));
    submit("form-capture", () => this.capture());
    submit("form-move", () => this.moveForm.send());
    submit("form-run", () => this.startRun());
    submit("form-calibrate", () => this.calibrate());
    el("btn-cal-revert").addEventListener("click", () => void this.revertCalibration());
    el("btn-stop").addEventListener("click", () => void this.stopRun());
    el("btn-fill-current").addEventListener("click", () => this.moveForm.fill(this.state?.pose, "the current pose"));
    el("btn-fill-desired").addEventListener("click", () => this.moveForm.fill(this.state?.desired?.pose, "the desired image's pose"));
    el("btn-live").addEventListener("click", () => this.showLive());
    el("btn-history").addEventListener("click", () => void this.history.load());
    el("btn-older").addEventListener("click", () => void this.history.load(true));
    const logScale = el<HTMLInputElement>("log-scale");
    logScale.addEventListener("change", () => [this.errT, this.errR].forEach((c) => c.setLog(logScale.checked)));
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
      this.compare.resize();
      this.dirty = true;
    });
    const frame = (): void => {
      if (this.dirty) this.redrawNow();
      requestAnimationFrame(frame);
    };
    requestAnimationFrame(frame);
    // Axes and frames before the first run.
    this.traj.forEach((t) => t.draw());
    void this.refreshState();
    void this.history.load();
    void this.targets.load();
    this.connect();
    setInterval(() => void this.refreshState(), 2000);
  }

  // ---- connection ----

  private setConn(s: "connected" | "connecting" | "reconnecting" | "unauthorised"): void {
    const c = el("conn");
    c.textContent = s;
    c.className = `badge ${s}`;
    // A link that was up and went down is an alarm (the lab may be running unwatched).
    if (s === "reconnecting" && this.wasConnected && this.conn === "connected") {
      this.alarm.raise("The connection to the lab was lost: reconnecting.");
    }
    if (s === "connected") this.wasConnected = true;
    this.conn = s;
    this.updateTitle();
  }

  private updateTitle(): void {
    document.title = pageTitle(this.conn, this.titleRun);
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
    // A state read answered before a run's or a plan's event must not undo it (refreshState).
    if (m.type === "run" || m.type === "plan") this.lifecycleEvents++;
    switch (m.type) {
      case "telemetry":
        this.onTelemetry(m);
        break;
      case "plan":
        this.targets.onPlan(m);
        break;
      case "target":
        void this.targets.load();
        break;
      case "run":
        el("run-status").textContent = `run ${m.run_id}: ${m.state}${m.state === "running" ? "" : ` — ${m.detail}`}`;
        el("run-status").dataset["state"] = m.state;
        el("run-status").dataset["run"] = String(m.run_id);
        this.titleRun = m.state === "running" ? { id: m.run_id, state: "running" } : { id: m.run_id, state: m.state, last: true };
        this.updateTitle();
        {
          const alarm = runAlarm(m.run_id, m.state, m.detail);
          if (alarm) this.alarm.raise(alarm);
        }
        if (m.state === "running") {
          el("iteration").textContent = "";
          if (this.liveRun !== m.run_id) {
            this.liveRun = m.run_id;
            this.lastIteration = 0;
            if (this.history.viewing === null) this.clearPlots();
          }
          this.moveForm.stale("a run moves the stage");
          // Stop and the run's reference at once, not at the next 2 s poll.
          if (this.state?.access !== "viewer") el("btn-stop").removeAttribute("disabled");
          void this.refreshState();
        } else {
          // The run's messages stop being true: say how it ended instead.
          const bad = ["failed", "diverged", "interrupted"].includes(m.state);
          this.endSaid = { id: m.run_id, text: `Run ${m.run_id} ${m.state}: ${m.detail}`, bad };
          this.forms.say("run", this.endSaid.text, bad);
          this.moveForm.stale("the run moved the stage");
          // The record is complete when its end is announced (one ordered store): plot the run
          // from it, so that whatever the stream skipped on a slow link is filled in.
          if (this.history.viewing === null && this.liveRun === m.run_id) void this.backfill(m.run_id, true);
          void this.history.load();
          void this.refreshState();
        }
        break;
      case "stage":
        showBusy(m.busy);
        if (m.pose) showPose(poseArray(m.pose), m.motion ?? "");
        this.moveForm.onStage(m.motion, m.moves, m.pose);
        break;
      case "lagged":
        el("note").textContent = `this view skipped ${m.skipped} messages (slow connection)`;
        // Fill the live run's plots again from its record.
        if (this.history.viewing === null && this.liveRun !== null) void this.backfill(this.liveRun, true);
        break;
      case "error":
        el("note").textContent = `server: ${m.error}`;
        break;
      default:
        break;
    }
  }

  private onTelemetry(t: TelemetryMsg): void {
    el("iteration").textContent = `iteration ${t.iteration}, image error ${sig(t.image_error_rms)} grey levels, level ${t.level}`;
    if (this.titleRun?.state === "running" && this.titleRun.id === t.run_id) {
      this.titleRun.iteration = t.iteration;
      this.updateTitle();
    }
    if (this.history.viewing !== null) return;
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
  /// With `onlyIfIncomplete` (a run's end, a lagged stream), the plots are rebuilt only when the
  /// record holds iterations they lack; a rebuild is drawn at once, in the same task as the
  /// clearing, so that no empty plot is ever seen.
  private async backfill(id: number, onlyIfIncomplete = false): Promise<void> {
    if (this.backfilling === id) return;
    this.backfilling = id;
    this.pending = [];
    try {
      const t = await this.api.get<TelemetryList>(`/api/runs/${id}/telemetry.json`);
      if (this.history.viewing !== null || this.liveRun !== id) return;
      const rows = t.telemetry.filter((m) => m.type === "telemetry");
      if (onlyIfIncomplete && rows.length === this.plotted && rows.every((m) => m.iteration <= this.lastIteration)) return;
      this.clearPlots();
      this.lastIteration = 0;
      for (const m of rows) {
        if (m.iteration > this.lastIteration) {
          this.pushTelemetry(m);
          this.lastIteration = m.iteration;
        }
      }
      this.redrawNow();
    } catch {
      /* the stream goes on; the gap stays */
    } finally {
      this.backfilling = null;
      for (const m of this.pending) this.onTelemetry(m);
      this.pending = [];
      this.dirty = true;
    }
  }

  private redrawNow(): void {
    this.dirty = false;
    [this.velT, this.velR, this.errT, this.errR, this.img].forEach((c) => c.redraw());
    this.traj.forEach((t) => t.draw());
    this.timing.draw();
  }

  private pushTelemetry(t: TelemetryMsg): void {
    this.plotted += 1;
    const v = velocityArray(t.velocity);
    const e = poseArray(t.pose_error);
    const b = boundArray(t.precision_bound);
    const x = t.iteration;
    this.velT.push(x, v.slice(0, 3));
    this.velR.push(x, v.slice(3));
    this.errT.push(x, [...e.slice(0, 3), ...b.slice(0, 3)]);
    this.errR.push(x, [...e.slice(3), ...b.slice(3)]);
    this.img.push(x, [t.image_error_rms]);
    this.traj.forEach((tr) => tr.push(t.object_camera));
    this.timing.push(t);
  }

  private clearPlots(): void {
    this.plotted = 0;
    [this.velT, this.velR, this.errT, this.errR, this.img].forEach((c) => c.clear());
    this.traj.forEach((t) => t.clear());
    this.timing.clear();
  }

  private setImage(id: string, url: string): void {
    const old = this.urls[id];
    if (old) URL.revokeObjectURL(old);
    this.urls[id] = url;
    const img = el<HTMLImageElement>(id);
    img.src = url;
    img.hidden = false;
  }

  private async onImage(f: ImageFrame): Promise<void> {
    if (this.history.viewing !== null) return;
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
    // The server holds the scale through a run (and per desired image): frames compare.
    // A 1-2-5 step, written as one ("5", not "5.00").
    const s = String(Number(scale.toPrecision(3)));
    el("error-scale-neg").textContent = `−${s}`;
    el("error-scale-pos").textContent = `+${s}`;
  }

  // ---- state and controls ----

  private async refreshState(): Promise<void> {
    try {
      const seen = this.lifecycleEvents;
      const s = await this.api.get<StateResponse>("/api/state");
      // A run or plan event came while the state was read: the read may be older than the
      // event, so read again rather than show a stopped plan running.
      if (this.lifecycleEvents !== seen) return void this.refreshState();
      this.state = s;
      // A prompt the server caused (401) goes once the state reads; one the operator opened
      // to switch tokens stays until a token is used.
      if (!this.switchingToken) el("token-bar").hidden = true;
      el("btn-change-token").hidden = !this.api.token;
      showPose(poseArray(s.pose), s.motion ?? "");
      this.moveForm.showLimits(s);
      this.moveForm.onStage(s.motion, s.moves, s.pose);
      showAccess(s.access ?? "open", !!s.run);
      this.showRunHeader(s);
      showController(s.controller);
      showCalibration(s.calibration);
      showBusy(s.busy);
      this.noise.show(s.noise);
      this.targets.showPlan(s.plan, s.last_plan);
      const d = s.desired;
      if (this.history.viewing === null) {
        el("desired-info").textContent = referenceLine(d);
        el("bound").textContent = s.precision_bound ? boundLine(s.precision_bound) : "—";
        el("bound-parts").textContent = partsLine(d?.bound_parts, d?.frames_needed);
      }
      if (s.access !== "viewer") el("btn-stop").toggleAttribute("disabled", !s.run);
      if (s.run && this.history.viewing === null && (this.liveRun !== s.run.id || this.firstState)) {
        this.liveRun = s.run.id;
        void this.backfill(s.run.id);
      }
      if (!s.run && s.last_run && this.firstState && this.history.viewing === null && this.liveRun === null) {
        // A page opened after a run shows that run, as the header says it ended.
        this.liveRun = s.last_run.id;
        void this.backfill(s.last_run.id);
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
    this.titleRun = s.run
      ? { id: s.run.id, state: s.run.state, iteration: this.titleRun?.id === s.run.id ? this.titleRun.iteration : s.run.iteration }
      : s.last_run
        ? { id: s.last_run.id, state: s.last_run.state, last: true }
        : null;
    this.updateTitle();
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
    void this.history.load();
  }


  private async halt(): Promise<void> {
    await this.forms.act("halt", () => this.api.post("/api/stage/halt"), "halted");
    this.moveForm.stale("the stage was halted");
  }

  private async capture(): Promise<void> {
    const body = this.forms.read("capture");
    if (body) await this.forms.act("capture", () => this.api.post("/api/desired", body), "Desired image captured.");
  }

  /// Calibrates around the current pose; the button waits while the stage makes its moves.
  private async calibrate(): Promise<void> {
    const read = this.forms.read("calibrate");
    if (!read) return;
    const flat = el<HTMLInputElement>("cal-flat").checked;
    const body: Record<string, number | boolean> = flat ? { ...read, flat_field: true } : read;
    const button = el<HTMLButtonElement>("btn-calibrate");
    button.disabled = true;
    this.forms.say("calibrate", `Calibrating: the stage moves each axis both ways${flat ? ", then over a 3 × 3 grid for the flat field" : ""}…`);
    const r = await this.forms.act("calibrate", () => this.api.post<CalibrationInfo>("/api/calibrate", body), "Calibrated: the next runs use this geometry.");
    button.disabled = document.body.classList.contains("read-only");
    if (r) showCalibration(r);
  }

  /// Undoes the applied calibration: the runs believe the configured geometry again.
  private async revertCalibration(): Promise<void> {
    const r = await this.forms.act<CalibrationRevert>("calibrate", () => this.api.post("/api/calibration/revert"), "Reverted: the next runs use the configured geometry.");
    if (r?.calibration) showCalibration(r.calibration);
  }

  private async startRun(): Promise<void> {
    const fields = this.forms.read("run");
    if (!fields) return;
    const feature = el<HTMLSelectElement>("run-feature").value;
    const body = { method: el<HTMLSelectElement>("run-method").value, ...(feature ? { feature } : {}), ...fields };
    const r = await this.forms.act("run", () => this.api.post<Created>("/api/runs", body), "Run started.");
    if (r) {
      this.forms.say("run", `Run ${r.id} started.`);
      this.liveRun = r.id;
      this.lastIteration = 0;
      el("iteration").textContent = "";
      this.showLive();
    }
  }

  private async stopRun(): Promise<void> {
    const id = this.state?.run?.id ?? this.liveRun;
    if (id === null || id === undefined) return;
    await this.forms.act("run", () => this.api.post(`/api/runs/${id}/stop`), `Stopping run ${id} after this step…`);
    const end = this.endSaid; // announced while the request was on its way: say that
    if (end?.id === id) this.forms.say("run", end.text, end.bad);
  }

  /// Back to live: the active run's plots from its start (not an empty chart), live captions.
  private showLive(): void {
    this.history.leave();
    this.clearPlots();
    this.lastIteration = 0;
    void this.refreshState();
    // The active run, else the one last shown live, else the last run the lab ran.
    const id = this.state?.run?.id ?? this.liveRun ?? this.state?.last_run?.id ?? null;
    if (id !== null) {
      this.liveRun = id;
      void this.backfill(id);
    }
  }
}

new Dashboard().init();
