import { describe, expect, it } from "vitest";
import { busyLine } from "../src/busy";

describe("busyLine", () => {
  it("counts a calibration's moves from one, then says what follows the last", () => {
    expect(busyLine({ kind: "calibration", id: 12, done: 0, total: 12 })).toBe("calibration 12: move 1 of 12");
    expect(busyLine({ kind: "calibration", id: 12, done: 11, total: 12 })).toBe("calibration 12: move 12 of 12");
    expect(busyLine({ kind: "calibration", id: 12, done: 12, total: 12 })).toBe("calibration 12: moves done, returning to the start and fitting");
  });
  it("counts a noise map's frames, never past the last", () => {
    expect(busyLine({ kind: "noise_map", done: 0, total: 50 })).toBe("noise map: frame 1 of 50");
    expect(busyLine({ kind: "noise_map", done: 50, total: 50 })).toBe("noise map: frame 50 of 50");
  });
});
