// The noise map panel (the seed's Fig. 6 on the page): `POST /api/noise-map` over n frames at
// rest, its summary and the map (darker = noisier) shown; the state's last map on every load.
// `noiseLine` is pure (unit-tested).
import type { Api } from "./api";
import { el } from "./dom";
import type { Forms } from "./forms";
import { sig } from "./format";
import type { NoiseSummary } from "./protocol.gen";

/// The summary in an operator's words, or "" when there is none.
export function noiseLine(s: NoiseSummary | null | undefined): string {
  if (!s) return "";
  return `σ per pixel over ${s.frames} frames: mean ${sig(s.mean_sigma)}, median ${sig(s.median_sigma)}, max ${sig(s.max_sigma)} grey levels; the precision bound assumes ${sig(s.sigma_for_bound)}`;
}

export class NoiseMap {
  private shown = "";

  constructor(private readonly api: Api, private readonly forms: Forms) {
    el("form-noise").addEventListener("submit", (e) => {
      e.preventDefault();
      void this.measure();
    });
  }

  /// The state's last map: its line, and the image when it changed.
  show(v: NoiseSummary | null | undefined): void {
    const line = noiseLine(v);
    el("noise-summary").textContent = line || "no noise map yet";
    if (line && line !== this.shown) {
      this.shown = line;
      void this.api.blobUrl("/api/images/noise.png").then((u) => {
        const img = el<HTMLImageElement>("img-noise");
        img.src = u;
        el("fig-noise").hidden = false;
        el("noise-scale-max").textContent = sig(v?.max_sigma);
      }, () => undefined);
    }
  }

  private async measure(): Promise<void> {
    const body = this.forms.read("noise");
    if (!body) return;
    const button = el<HTMLButtonElement>("btn-noise");
    button.disabled = true;
    this.forms.say("noise", "Measuring: the stage stays at rest…");
    const r = await this.forms.act("noise", () => this.api.post<NoiseSummary>("/api/noise-map", body), "Noise map measured.");
    button.disabled = document.body.classList.contains("read-only");
    if (r) this.show(r);
  }
}
