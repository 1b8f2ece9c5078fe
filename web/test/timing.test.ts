import { describe, expect, it } from "vitest";
import { duration, layout, partsOf, phaseMs, timingLine } from "../src/timing";
import type { TelemetryMsg } from "../src/protocol.gen";

describe("layout", () => {
  it("puts the phases end to end on one scale: the longest iteration spans the width", () => {
    const bars = layout([{ iteration: 1, ms: [0, 30, 10, 0, 60] }, { iteration: 2, ms: [0, 25, 25, 0, 0] }], 200, 6);
    // 100 ms spans 200 px: 2 px per ms; zero phases are left out.
    expect(bars[0]).toEqual({ iteration: 1, y: 0, segments: [{ phase: 1, x: 0, w: 60 }, { phase: 2, x: 60, w: 20 }, { phase: 4, x: 80, w: 120 }] });
    expect(bars[1]).toEqual({ iteration: 2, y: 6, segments: [{ phase: 1, x: 0, w: 50 }, { phase: 2, x: 50, w: 50 }] });
    expect(layout([{ iteration: 1, ms: [0, 0, 0, 0, 0] }], 200, 6)[0]!.segments).toEqual([]);
  });
});

describe("timingLine", () => {
  it("names the last iteration's phases and each phase's share of the time shown", () => {
    const line = timingLine([{ iteration: 1, ms: [0, 100, 50, 0, 850] }, { iteration: 2, ms: [0, 133, 6.6, 0.003, 0] }]);
    expect(line).toBe("iteration 2: pose 0 ms, acquire 133 ms, compute 6.6 ms, command 0.0030 ms, motion 0 ms. " +
      "Over the 2 iterations shown (1.14 s): pose 0 %, acquire 20 %, compute 5 %, command 0 %, motion 75 %");
    expect(timingLine([])).toBe("—");
    expect(duration(1159)).toBe("1.16 s");
  });
  it("names the acquisition's and the motion's parts where the devices tell them, and the stale frames refused", () => {
    const parts = partsOf({ wait_ms: 0.5, exposure_ms: 110, readout_ms: 16, settle_ms: 19, stale_frames: 2 } as unknown as TelemetryMsg);
    const line = timingLine([{ iteration: 1, ms: [0, 126.5, 2, 0, 20], parts }]);
    expect(line).toBe("iteration 1: pose 0 ms, acquire 127 ms (wait 0.50 ms, exposure 110 ms, readout 16 ms), compute 2.0 ms, " +
      "command 0 ms, motion 20 ms (settle 19 ms). Over the 1 iterations shown (149 ms): pose 0 %, acquire 85 %, compute 1 %, " +
      "command 0 %, motion 13 %. Stale frames refused: 2.");
    // A camera that does not say when it exposed: no parts named.
    const none = partsOf({ readout_ms: 30 } as unknown as TelemetryMsg);
    expect(timingLine([{ iteration: 1, ms: [0, 30, 1, 0, 0], parts: none }])).not.toContain("exposure");
  });
  it("reads a record from before the phases were measured as zeros beside its compute time", () => {
    expect(phaseMs({ compute_ms: 5, total_ms: 9 } as unknown as TelemetryMsg)).toEqual([0, 0, 5, 0, 0]);
  });
});
