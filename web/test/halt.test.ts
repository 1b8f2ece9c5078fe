import { describe, expect, it } from "vitest";
import { escHalts } from "../src/halt";
import { referenceLine } from "../src/forms";

describe("escHalts", () => {
  it("halts with no dialog open, except while the token is typed", () => {
    expect(escHalts(false, undefined)).toBe(true);
    expect(escHalts(false, "mv-x_um")).toBe(true);
    expect(escHalts(false, "token")).toBe(false);
  });
  it("never halts while a dialog is open (Esc closes the dialog)", () => {
    expect(escHalts(true, undefined)).toBe(false);
    expect(escHalts(true, "insp-scale")).toBe(false);
  });
});

describe("referenceLine", () => {
  const pose = { x_um: 200, y_um: -150, z_um: 0, rx_deg: 0, ry_deg: 0, rz_deg: 1 };
  it("names a stored target, and says nothing of one for the desired image in memory", () => {
    const d = { captured_at: 0, frames: 2, pose };
    expect(referenceLine({ ...d, target: "site-b" })).toMatch(/^target site-b, captured .* at \(x 200\.000 µm.*\), 2 frames$/);
    expect(referenceLine(d)).toMatch(/^captured /);
    expect(referenceLine(null)).toBe("no desired image yet");
  });
});
