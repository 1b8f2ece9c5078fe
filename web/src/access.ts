// A viewer's page: read-only, with the reason on every control it disables.
import { el } from "./dom";

/// A viewer's page says it is read-only and disables what the token cannot do, with the
/// reason; HALT stays enabled (the server lets anyone who may watch the stage stop it).
export function showAccess(access: string, runActive: boolean): void {
  const viewer = access === "viewer";
  document.body.classList.toggle("read-only", viewer);
  el("access").hidden = !viewer;
  const reason = "read-only: the viewer's token cannot move the stage, capture or run";
  document.querySelectorAll<HTMLInputElement | HTMLButtonElement | HTMLSelectElement>(
    "#controls input, #controls button, #controls select, #targets form input, #targets form button, #targets form select, #targets button.acts",
  ).forEach((c) => {
    if (viewer) {
      if (c.dataset["readOnly"] === undefined) c.dataset["title"] = c.title;
      c.disabled = true;
      c.title = reason;
      c.dataset["readOnly"] = "1";
    } else if (c.dataset["readOnly"]) {
      delete c.dataset["readOnly"];
      c.title = c.dataset["title"] ?? "";
      c.disabled = c.id === "btn-stop" ? !runActive : false;
    }
  });
}
