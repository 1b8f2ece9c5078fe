import { describe, expect, it } from "vitest";
import { AT_TARGET_DEG, AT_TARGET_UM, endOfMove, moveEnded } from "../src/moveform";

describe("a move's end, read from one state", () => {
  it("has not ended before the server has commanded it, or while the stage moves", () => {
    expect(moveEnded(3, 2, "stopped")).toBe(false); // the state is from before move 3
    expect(moveEnded(3, 3, "moving")).toBe(false);
    expect(moveEnded(3, 3, "settling")).toBe(false); // at the target, still ringing down
  });
  it("has ended once its number is reached and the stage is not moving, even if `moving` was never seen", () => {
    expect(moveEnded(3, 3, "stopped")).toBe(true);
    expect(moveEnded(3, 3, "holding")).toBe(true);
    // A later move (another client's) has also ended: so has this one.
    expect(moveEnded(3, 5, "stopped")).toBe(true);
  });
});

describe("what the form says when a move ends", () => {
  const target = [100, -20, 5, 0.5, 0, -1];
  it("says at the target within the tolerance on every axis", () => {
    const pose = target.map((v, i) => v + (i < 3 ? AT_TARGET_UM : AT_TARGET_DEG) * 0.9 * (i % 2 ? -1 : 1));
    expect(endOfMove(target, pose)).toBe("At the target.");
  });
  it("says how far off a stage stopped short (a halt from elsewhere), per kind of axis", () => {
    const pose = [...target];
    pose[1] = -20.25; // 0.25 µm short on y
    pose[5] = -1.002; // 0.002° on θz
    expect(endOfMove(target, pose)).toBe("Stopped off the target: by 250 nm, 0.00200°.");
  });
  it("never says at the target for an unknown pose", () => {
    const pose = [...target];
    pose[2] = Number.NaN;
    expect(endOfMove(target, pose)).toMatch(/^Stopped off the target/);
  });
});
