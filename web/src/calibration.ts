// The calibration panel: what `POST /api/calibrate` (and the state's `calibration`) says, in an
// operator's words. `calibrationRows` is pure (unit-tested); `showCalibration` writes the panel.
import { el } from "./dom";
import { sig } from "./format";
import type { CalibrationResult, CameraGeometry, GeometryReport } from "./protocol.gen";

/// A calibration as the panel shows it: the state's (`CalibrationInfo`, which may be reverted)
/// or a record's (`CalibrationResult`).
export type Shown = CalibrationResult & { reverted?: boolean | null };
type Key = keyof CameraGeometry | "specimen_thickness_mm";

/// One line per fitted quantity: value ± standard uncertainty (two significant digits) with its
/// unit, what it replaced ("was ..."; the geometry the servo believed before), the working
/// distance marked unobservable under parallel projection; then the residual, the flat field
/// when one was measured, each warning, and whether the runs use the fit.
export function calibrationRows(c: Shown | null | undefined): [string, string][] {
  if (!c) return [];
  const u = c.uncertainty;
  // key, label, unit, decimals of the value, words after the number
  const fields: [Key, string, string, number, string][] = [
    ["rotation_deg", "Rotation about the axis", "°", 3, ""],
    ["tilt_deg", "Tilt", "°", 3, ""],
    ["tilt_direction_deg", "Tilt about the axis at", "°", 1, " from the camera's x"],
    ["pixel_um", "Pixel pitch (object side)", " µm", 4, ""],
    ["working_distance_mm", "Working distance", " mm", 2, ""],
    ["offset_x_um", "Axis meets the specimen at x", " µm", 1, ""],
    ["offset_y_um", "Axis meets the specimen at y", " µm", 1, ""],
    ["specimen_thickness_mm", "Specimen above the pivot", " mm", 3, ""],
  ];
  const read = (side: GeometryReport | null | undefined, key: Key): number | null | undefined =>
    key === "specimen_thickness_mm" ? side?.stage.specimen_thickness_mm : side?.camera[key];
  const rows: [string, string][] = [];
  for (const [key, label, unit, digits, words] of fields) {
    const value = read(c, key);
    if (value === null || value === undefined) {
      rows.push([label, "unobservable (parallel projection)"]);
      continue;
    }
    const s = u[key];
    const pm = typeof s === "number" && Number.isFinite(s) ? ` ± ${sig(s, 2)}${unit}` : "";
    const was = read(c.before, key);
    const before = typeof was === "number" ? ` (was ${was.toFixed(digits)}${unit})` : "";
    rows.push([label, `${value.toFixed(digits)}${unit}${pm}${words}${before}`]);
  }
  if (typeof c.residual_px === "number") rows.push(["Residual", `${sig(c.residual_px, 2)} px`]);
  const f = c.flat_field;
  if (f) {
    rows.push(["Flat field", `the darkest corner ${(100 * f.corner_falloff).toFixed(1)} % below the centre (${f.equations} pixel pairs, ${f.step_px.toFixed(0)} px grid)`]);
  }
  for (const w of c.warnings) rows.push(["Warning", w]);
  rows.push(["Runs use it", c.applied ? "yes" : c.reverted ? "no (reverted to the configured geometry)" : "no (not applied)"]);
  return rows;
}

/// Fills the panel's list (`#cal-result`) from a calibration, or says there is none.
export function showCalibration(v: Shown | null | undefined): void {
  const dl = el("cal-result");
  dl.replaceChildren();
  const rows = calibrationRows(v);
  el("cal-summary").textContent = rows.length ? "" : "not calibrated: the servo believes the config's geometry";
  // Something to undo: an applied fit (a viewer's page keeps every control disabled).
  const applied = v?.applied === true;
  el<HTMLButtonElement>("btn-cal-revert").disabled = !applied || document.body.classList.contains("read-only");
  for (const [k, val] of rows) {
    const dt = document.createElement("dt");
    dt.textContent = k;
    const dd = document.createElement("dd");
    dd.textContent = val;
    if (k === "Warning") dd.className = "error";
    dl.append(dt, dd);
  }
}
