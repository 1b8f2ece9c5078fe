// Where the operator halts from: the HALT button in the header, Esc anywhere on the page, and
// the HALT inside each dialog. A modal dialog makes the page behind it inert (its HALT greyed),
// and on a phone there is no Esc, so every dialog carries its own HALT; Esc with a dialog open
// closes the dialog (what Esc means in a dialog) and does not halt.
import { el } from "./dom";

/// Whether Esc should halt: no dialog is open, and the operator is not typing a token.
export function escHalts(dialogOpen: boolean, targetId: string | undefined): boolean {
  return !dialogOpen && targetId !== "token";
}

/// Wires `halt` to the header's button, Esc, and each dialog's `.dialog-halt` button.
export function wireHalt(halt: () => void): void {
  el("btn-halt").addEventListener("click", halt);
  for (const b of Array.from(document.querySelectorAll<HTMLButtonElement>(".dialog-halt"))) b.addEventListener("click", halt);
  document.addEventListener("keydown", (e) => {
    if (e.key !== "Escape") return;
    const open = document.querySelector("dialog[open]") !== null;
    if (escHalts(open, (e.target as HTMLElement | null)?.id)) halt();
  });
}
