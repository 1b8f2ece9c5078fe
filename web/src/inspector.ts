// The image inspector: a click on any image opens it at full resolution in a dialog, with zoom
// (wheel, + / −, 1:1, fit) and pan (drag), the pixel under the cursor (current, desired and
// error I − I* in grey levels, or the noise map's σ), the error image in a symmetric colour
// scale the operator chooses (± grey levels; empty: the largest |error| shown), and a PNG of
// what is on screen. The error is computed here from the current and desired images as shown
// (8-bit). `View` arithmetic and the readouts are pure (unit-tested).
import { diverging } from "./colormap";
import { el } from "./dom";
import { noiseLine } from "./noisemap";
import type { NoiseSummary } from "./protocol.gen";

/// Where the image sits on the canvas: screen = offset + image · zoom.
export interface View {
  zoom: number;
  ox: number;
  oy: number;
}

/// Zooms by `factor` keeping the image point under (sx, sy) where it is; 1/16 to 64.
export function zoomAbout(v: View, factor: number, sx: number, sy: number): View {
  const zoom = Math.min(64, Math.max(1 / 16, v.zoom * factor));
  const k = zoom / v.zoom;
  return { zoom, ox: sx - (sx - v.ox) * k, oy: sy - (sy - v.oy) * k };
}

/// The whole image in a w × h canvas, centred.
export function fit(iw: number, ih: number, w: number, h: number): View {
  const zoom = Math.min(w / iw, h / ih);
  return { zoom, ox: (w - iw * zoom) / 2, oy: (h - ih * zoom) / 2 };
}

/// The image pixel under a screen point, or null outside the image.
export function pixelAt(v: View, sx: number, sy: number, iw: number, ih: number): [number, number] | null {
  const x = Math.floor((sx - v.ox) / v.zoom);
  const y = Math.floor((sy - v.oy) / v.zoom);
  return x >= 0 && y >= 0 && x < iw && y < ih ? [x, y] : null;
}

/// The noise map's σ at a grey level (255 is σ = 0, 0 the largest σ of the map).
export function sigmaFromGrey(grey: number, maxSigma: number): number {
  return ((255 - grey) / 255) * maxSigma;
}

/// The automatic error scale: the largest |error|, at least 1 grey level.
export function autoScale(err: Float32Array): number {
  let m = 0;
  for (const e of err) m = Math.max(m, Math.abs(e));
  return Math.max(1, m);
}

type Kind = "current" | "desired" | "error" | "noise" | "final";

/// Grey levels of an image element (the red channel of what the browser decoded).
function greys(img: CanvasImageSource, w: number, h: number): Uint8ClampedArray {
  const c = document.createElement("canvas");
  [c.width, c.height] = [w, h];
  const g = c.getContext("2d", { willReadFrequently: true })!;
  g.drawImage(img, 0, 0);
  const rgba = g.getImageData(0, 0, w, h).data;
  const out = new Uint8ClampedArray(w * h);
  for (let i = 0; i < out.length; i++) out[i] = rgba[i * 4] as number;
  return out;
}

export class Inspector {
  private kind: Kind = "current";
  private w = 0;
  private h = 0;
  private cur: Uint8ClampedArray | null = null;
  private des: Uint8ClampedArray | null = null;
  private err: Float32Array | null = null;
  private shown = document.createElement("canvas");
  private view: View = { zoom: 1, ox: 0, oy: 0 };
  private drag: { x: number; y: number; v: View } | null = null;

  /// `noise` is the last noise map's summary (the state's `noise`).
  constructor(private readonly noise: () => NoiseSummary | null | undefined) {
    const open = (id: string, kind: Kind): void => {
      const e = el(id);
      e.classList.add("inspectable");
      e.title = "Click to inspect at full resolution";
      e.addEventListener("click", () => this.open(kind));
    };
    open("img-current", "current");
    open("img-desired", "desired");
    open("img-error", "error");
    open("img-noise", "noise");
    open("img-final", "final");
    el("insp-kind").addEventListener("change", () => this.open(el<HTMLSelectElement>("insp-kind").value as Kind));
    el("insp-scale").addEventListener("input", () => this.render());
    el("insp-close").addEventListener("click", () => el<HTMLDialogElement>("inspector").close());
    el("insp-fit").addEventListener("click", () => this.fitView());
    el("insp-one").addEventListener("click", () => this.zoomTo(1));
    el("insp-in").addEventListener("click", () => this.zoomBy(2));
    el("insp-out").addEventListener("click", () => this.zoomBy(0.5));
    el("insp-png").addEventListener("click", () => this.savePng());
    const c = el<HTMLCanvasElement>("insp-canvas");
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const r = c.getBoundingClientRect();
      const k = c.width / r.width;
      this.view = zoomAbout(this.view, e.deltaY < 0 ? 1.25 : 0.8, (e.clientX - r.left) * k, (e.clientY - r.top) * k);
      this.paint();
    });
    c.addEventListener("pointerdown", (e) => {
      this.drag = { x: e.clientX, y: e.clientY, v: this.view };
      c.setPointerCapture(e.pointerId);
    });
    c.addEventListener("pointerup", () => (this.drag = null));
    c.addEventListener("pointermove", (e) => {
      const r = c.getBoundingClientRect();
      if (this.drag) {
        const d = this.drag;
        const k = c.width / r.width;
        this.view = { zoom: d.v.zoom, ox: d.v.ox + (e.clientX - d.x) * k, oy: d.v.oy + (e.clientY - d.y) * k };
        this.paint();
      }
      this.readout(e.clientX - r.left, e.clientY - r.top);
    });
  }

  /// Opens the dialog on one image: its pixels read from the page's images.
  open(kind: Kind): void {
    this.kind = kind;
    el<HTMLSelectElement>("insp-kind").value = kind;
    const img = (id: string): HTMLImageElement => el<HTMLImageElement>(id);
    const cur = img(kind === "final" ? "img-final" : "img-current");
    const des = img("img-desired");
    const base = kind === "noise" ? img("img-noise") : kind === "desired" ? des : cur;
    const [w, h] = [base.naturalWidth, base.naturalHeight];
    if ((w === 0 || h === 0) && base.getAttribute("src") && !base.complete) {
      // The stream swapped the image and the new one is still decoding: open it once it is in.
      base.addEventListener("load", () => this.open(kind), { once: true });
      return;
    }
    if (w === 0 || h === 0) {
      el("insp-readout").textContent = "this image is not available yet";
    } else {
      [this.w, this.h] = [w, h];
      this.cur = kind === "noise" ? greys(base, w, h) : cur.naturalWidth === w ? greys(cur, w, h) : null;
      this.des = des.naturalWidth === w && des.naturalHeight === h ? greys(des, w, h) : null;
      this.err = null;
      if (this.cur && this.des && kind !== "noise") {
        const e = new Float32Array(w * h);
        for (let i = 0; i < e.length; i++) e[i] = (this.cur[i] as number) - (this.des[i] as number);
        this.err = e;
      }
    }
    const d = el<HTMLDialogElement>("inspector");
    if (!d.open) d.showModal();
    el("insp-scale-row").hidden = kind !== "error";
    // The noise map comes with its statistics.
    el("insp-stats").textContent = kind === "noise" ? noiseLine(this.noise()) : "";
    this.render();
    this.fitView();
  }

  /// The image as the operator chose to see it, at full resolution, into `shown`.
  private render(): void {
    const { w, h } = this;
    if (w === 0) return;
    [this.shown.width, this.shown.height] = [w, h];
    const g = this.shown.getContext("2d")!;
    const out = g.createImageData(w, h);
    let scale = 1;
    if (this.kind === "error" && this.err) {
      const typed = Number(el<HTMLInputElement>("insp-scale").value);
      scale = typed > 0 && Number.isFinite(typed) ? typed : autoScale(this.err);
      el("insp-scale-said").textContent = `± ${scale.toFixed(1)} grey levels${typed > 0 ? "" : " (the largest |error|)"}`;
    }
    const src = this.kind === "desired" ? this.des : this.cur;
    for (let i = 0; i < w * h; i++) {
      const [r, gr, b] =
        this.kind === "error" && this.err ? diverging((this.err[i] as number) / scale) : [src?.[i] ?? 0, src?.[i] ?? 0, src?.[i] ?? 0];
      out.data.set([r, gr, b, 255], i * 4);
    }
    g.putImageData(out, 0, 0);
    this.paint();
  }

  private paint(): void {
    const c = el<HTMLCanvasElement>("insp-canvas");
    const g = c.getContext("2d")!;
    g.imageSmoothingEnabled = false;
    g.fillStyle = "#444";
    g.fillRect(0, 0, c.width, c.height);
    g.drawImage(this.shown, this.view.ox, this.view.oy, this.w * this.view.zoom, this.h * this.view.zoom);
    el("insp-zoom").textContent = `${Math.round(this.view.zoom * 100)} %`;
    c.dataset["zoom"] = String(this.view.zoom);
  }

  private fitView(): void {
    const c = el<HTMLCanvasElement>("insp-canvas");
    if (this.w > 0) this.view = fit(this.w, this.h, c.width, c.height);
    this.paint();
  }

  private zoomTo(z: number): void {
    this.zoomBy(z / this.view.zoom);
  }

  private zoomBy(f: number): void {
    const c = el<HTMLCanvasElement>("insp-canvas");
    this.view = zoomAbout(this.view, f, c.width / 2, c.height / 2);
    this.paint();
  }

  /// What is under the cursor, in grey levels.
  private readout(sx: number, sy: number): void {
    const c = el<HTMLCanvasElement>("insp-canvas");
    const k = c.width / c.getBoundingClientRect().width;
    const p = pixelAt(this.view, sx * k, sy * k, this.w, this.h);
    const r = el("insp-readout");
    if (!p) {
      r.textContent = "";
      return;
    }
    const i = p[1] * this.w + p[0];
    const at = `x ${p[0]}, y ${p[1]}: `;
    if (this.kind === "noise") {
      const m = this.noise()?.max_sigma;
      const grey = this.cur?.[i] ?? 0;
      r.textContent = at + (m === undefined ? `grey ${grey}` : `σ ${sigmaFromGrey(grey, m).toFixed(2)} grey levels`);
      return;
    }
    const v = (a: Uint8ClampedArray | null): string => (a ? String(a[i]) : "—");
    const e = this.err ? String(this.err[i]) : "—";
    r.textContent = `${at}current ${v(this.cur)}, desired ${v(this.des)}, error ${e} grey levels`;
  }

  private savePng(): void {
    el<HTMLCanvasElement>("insp-canvas").toBlob((b) => {
      if (!b) return;
      const a = document.createElement("a");
      a.href = URL.createObjectURL(b);
      a.download = `photoservo-${this.kind}.png`;
      a.click();
    });
  }
}
