import { describe, expect, it } from "vitest";
import { pageTitle, runAlarm } from "../src/attention";

describe("the page title tells a background tab the truth", () => {
  it("says a lost or refused connection first", () => {
    expect(pageTitle("reconnecting", { id: 3, state: "running", iteration: 9 })).toBe("photoservo — reconnecting");
    expect(pageTitle("unauthorised", null)).toBe("photoservo — unauthorised");
  });
  it("says the run, its state and iteration", () => {
    expect(pageTitle("connected", { id: 3, state: "running", iteration: 9 })).toBe("photoservo — run 3 running, iteration 9");
    expect(pageTitle("connected", { id: 3, state: "running" })).toBe("photoservo — run 3 running");
    expect(pageTitle("connected", { id: 3, state: "diverged", last: true })).toBe("photoservo — last run 3 diverged");
    expect(pageTitle("connected", null)).toBe("photoservo — idle");
  });
});

describe("which run ends raise an alarm", () => {
  it("raises for divergence, failure and interruption, not for a converged or stopped run", () => {
    expect(runAlarm(4, "diverged", "pose error on rx")).toBe("Run 4 diverged: pose error on rx");
    expect(runAlarm(4, "failed", "stage: timeout")).toBe("Run 4 failed: stage: timeout");
    expect(runAlarm(4, "interrupted", "server restarted")).not.toBeNull();
    expect(runAlarm(4, "converged", "ok")).toBeNull();
    expect(runAlarm(4, "stopped", "by the operator")).toBeNull();
  });
});
