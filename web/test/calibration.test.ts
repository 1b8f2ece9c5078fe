import { describe, expect, it } from "vitest";
import { calibrationRows, type Shown } from "../src/calibration";
import type { CameraGeometry, Uncertainty } from "../src/protocol.gen";

const none: Uncertainty = {};
const camera = (c: Partial<CameraGeometry>): CameraGeometry => ({
  rotation_deg: 0, tilt_deg: 0, tilt_direction_deg: 0, pixel_um: 20, working_distance_mm: 50, offset_x_um: 0, offset_y_um: 0, ...c,
});
const shown = (s: Partial<Shown>): Shown => ({
  camera: camera({}), stage: { specimen_thickness_mm: 0.8 }, uncertainty: none, residual_px: 0, warnings: [], moves: [], applied: true, ...s,
});

describe("calibrationRows", () => {
  it("says every fitted value with its uncertainty and unit, then the residual", () => {
    const rows = calibrationRows(shown({
      camera: { rotation_deg: 37.0127, tilt_deg: 4.0268, tilt_direction_deg: 0.01, pixel_um: 12.99382, working_distance_mm: 64.931, offset_x_um: 401.07, offset_y_um: -248.9 },
      stage: { specimen_thickness_mm: 1.3029 },
      uncertainty: { rotation_deg: 0.0047, tilt_deg: 0.0079, pixel_um: 0.0008, working_distance_mm: 0.05, offset_x_um: 0.16, offset_y_um: 1.43, specimen_thickness_mm: 0.0009 },
      residual_px: 0.00113,
      applied: true,
    }));
    expect(rows[0]).toEqual(["Rotation about the axis", "37.013° ± 0.0047°"]);
    expect(rows).toContainEqual(["Pixel pitch (object side)", "12.9938 µm ± 0.00080 µm"]);
    // An uncertainty below the value's last decimal keeps its digits (it was "± 0.000 mm").
    expect(rows).toContainEqual(["Specimen above the pivot", "1.303 mm ± 0.00090 mm"]);
    expect(rows).toContainEqual(["Tilt about the axis at", "0.0° from the camera's x"]);
    expect(rows).toContainEqual(["Residual", "0.0011 px"]);
    expect(rows.at(-1)).toEqual(["Runs use it", "yes"]);
  });

  it("says the unit once, before the words, and what each value replaced", () => {
    const rows = calibrationRows(shown({
      camera: camera({ rotation_deg: 3.01, tilt_deg: 1, tilt_direction_deg: 0.04 }),
      uncertainty: { tilt_direction_deg: 0.3 },
      before: { camera: camera({ rotation_deg: 3, tilt_deg: 1, tilt_direction_deg: 0 }), stage: { specimen_thickness_mm: 0.8 } },
      applied: false,
      reverted: true,
    }));
    expect(rows).toContainEqual(["Tilt about the axis at", "0.0° ± 0.30° from the camera's x (was 0.0°)"]);
    expect(rows[0]).toEqual(["Rotation about the axis", "3.010° (was 3.000°)"]);
    expect(rows.at(-1)).toEqual(["Runs use it", "no (reverted to the configured geometry)"]);
  });

  it("marks the working distance unobservable and lists warnings", () => {
    const rows = calibrationRows(shown({
      camera: camera({ rotation_deg: 1, pixel_um: 2, working_distance_mm: null }),
      uncertainty: { working_distance_mm: null },
      residual_px: 0.3,
      warnings: ["the residual is 0.300 px"],
    }));
    expect(rows).toContainEqual(["Working distance", "unobservable (parallel projection)"]);
    expect(rows).toContainEqual(["Warning", "the residual is 0.300 px"]);
    expect(rows.find((r) => r[0] === "Rotation about the axis")?.[1]).toBe("1.000°");
  });

  it("says the flat field's falloff when one was measured, and nothing of it otherwise", () => {
    const rows = calibrationRows(shown({ flat_field: { corner_falloff: 0.2503, equations: 822258, rms_residual: 0.017, step_px: 42.67 } }));
    expect(rows).toContainEqual(["Flat field", "the darkest corner 25.0 % below the centre (822258 pixel pairs, 43 px grid)"]);
    expect(calibrationRows(shown({})).some((r) => r[0] === "Flat field")).toBe(false);
  });

  it("has nothing to say without a calibration", () => {
    expect(calibrationRows(null)).toEqual([]);
    expect(calibrationRows(undefined)).toEqual([]);
  });
});
