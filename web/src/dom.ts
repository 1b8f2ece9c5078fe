// The page's elements by id: a missing one is a bug in index.html, said at once.

export function el<T extends HTMLElement = HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`missing element #${id}`);
  return e as T;
}

/// Keeps `--header-h` at the sticky header's height, so that what the page scrolls to (a past
/// run's title, the comparison) lands below the header, not under it (`scroll-margin-top`).
export function trackHeaderHeight(): void {
  const header = document.querySelector("header");
  if (!header) return;
  const set = (): void => document.documentElement.style.setProperty("--header-h", `${header.offsetHeight}px`);
  set();
  if (typeof ResizeObserver !== "undefined") new ResizeObserver(set).observe(header);
}
