// The calibration panel: what `POST /api/calibrate` (and the state's `calibration`) says, in an
// operator's words. `calibrationRows` is pure (unit-tested); `showCalibration` writes the panel.
import { el } from "./dom";

/// One line per fitted quantity: value ± standard uncertainty with its unit, the working
/// distance marked unobservable under parallel projection; then the residual, each warning,
/// and whether the runs use the fit.
export function calibrationRows(v: unknown): [string, string][] {
  const c = (v ?? {}) as {
    camera?: Record<string, number | null>;
    stage?: Record<string, number | null>;
    uncertainty?: Record<string, number | null>;
    residual_px?: number;
    warnings?: string[];
    applied?: boolean;
  };
  if (!c.camera) return [];
  const u = c.uncertainty ?? {};
  const fields: [string, string, string, number][] = [
    ["rotation_deg", "Rotation about the axis", "°", 3],
    ["tilt_deg", "Tilt", "°", 3],
    ["tilt_direction_deg", "Tilt about the axis at", "° from the camera's x", 1],
    ["pixel_um", "Pixel pitch (object side)", " µm", 4],
    ["working_distance_mm", "Working distance", " mm", 2],
    ["offset_x_um", "Axis meets the specimen at x", " µm", 1],
    ["offset_y_um", "Axis meets the specimen at y", " µm", 1],
    ["specimen_thickness_mm", "Specimen above the pivot", " mm", 3],
  ];
  const rows: [string, string][] = [];
  for (const [key, label, unit, digits] of fields) {
    const value = key === "specimen_thickness_mm" ? c.stage?.[key] : c.camera[key];
    if (value === null || value === undefined) {
      rows.push([label, "unobservable (parallel projection)"]);
      continue;
    }
    const s = u[key];
    const pm = typeof s === "number" && Number.isFinite(s) ? ` ± ${s.toFixed(digits)}${unit}` : "";
    rows.push([label, `${value.toFixed(digits)}${unit}${pm}`]);
  }
  if (typeof c.residual_px === "number") rows.push(["Residual", `${c.residual_px.toFixed(4)} px`]);
  for (const w of c.warnings ?? []) rows.push(["Warning", w]);
  if (c.applied !== undefined) rows.push(["Runs use it", c.applied ? "yes" : "no (not applied)"]);
  return rows;
}

/// Fills the panel's list (`#cal-result`) from a calibration, or says there is none.
export function showCalibration(v: unknown): void {
  const dl = el("cal-result");
  dl.replaceChildren();
  const rows = calibrationRows(v);
  el("cal-summary").textContent = rows.length ? "" : "not calibrated: the servo believes the config's geometry";
  for (const [k, val] of rows) {
    const dt = document.createElement("dt");
    dt.textContent = k;
    const dd = document.createElement("dd");
    dd.textContent = val;
    if (k === "Warning") dd.className = "error";
    dl.append(dt, dd);
  }
}
