// What must reach an operator who is not looking: the page title (a background tab tells the
// truth) and alarms that stay until acknowledged (a divergence, a failed run, a lost link).
// The decisions are pure functions (tested in web/test/attention.test.ts); `Alarm` holds the
// banner.

/// Run states that raise an alarm when a run ends in them.
export const ALARM_STATES = ["diverged", "failed", "interrupted"];

export interface RunView {
  id: number;
  state: string;
  iteration?: number | null;
  last?: boolean;
}

/// The page title for the connection and the run in view.
export function pageTitle(conn: string, run: RunView | null): string {
  if (conn !== "connected") return `photoservo — ${conn}`;
  if (!run) return "photoservo — idle";
  if (run.state === "running") {
    return `photoservo — run ${run.id} running${run.iteration ? `, iteration ${run.iteration}` : ""}`;
  }
  return `photoservo — ${run.last ? "last run" : "run"} ${run.id} ${run.state}`;
}

/// The alarm a run's end raises, or null.
export function runAlarm(id: number, state: string, detail: string): string | null {
  return ALARM_STATES.includes(state) ? `Run ${id} ${state}: ${detail}` : null;
}

/// The banner: shown with the newest alarm's text and its time, hidden only by the operator; an
/// unacknowledged alarm is kept in `store` (the browser's localStorage) so that a reload or a
/// second tab of the same browser still shows it.
export class Alarm {
  static readonly KEY = "photoservo.alarm";
  constructor(
    private box: HTMLElement,
    private text: HTMLElement,
    ack: HTMLElement,
    private store: Storage | null = null,
  ) {
    ack.addEventListener("click", () => this.acknowledge());
    const kept = this.store?.getItem(Alarm.KEY);
    if (kept) this.show(kept);
  }
  raise(message: string, at: Date = new Date()): void {
    const line = `${at.toLocaleTimeString()} — ${message}`;
    this.store?.setItem(Alarm.KEY, line);
    this.show(line);
  }
  acknowledge(): void {
    this.store?.removeItem(Alarm.KEY);
    this.box.hidden = true;
  }
  get raised(): boolean {
    return !this.box.hidden;
  }
  private show(line: string): void {
    this.text.textContent = line;
    this.box.hidden = false;
  }
}
