// REST calls with the bearer token; every 4xx/5xx becomes an ApiError carrying the server's
// {error, field?}.
import type { ErrorBody } from "./protocol.gen";

export class ApiError extends Error {
  constructor(readonly status: number, message: string, readonly field?: string) {
    super(message);
  }
}

export class Api {
  token: string | null;

  constructor(readonly base = "") {
    this.token = typeof localStorage !== "undefined" ? localStorage.getItem("photoservo.token") : null;
  }

  setToken(t: string | null): void {
    this.token = t;
    if (t) localStorage.setItem("photoservo.token", t);
    else localStorage.removeItem("photoservo.token");
  }

  headers(): Record<string, string> {
    const h: Record<string, string> = { "content-type": "application/json" };
    if (this.token) h["authorization"] = `Bearer ${this.token}`;
    return h;
  }

  async request<T>(method: string, path: string, body?: unknown): Promise<T> {
    const init: RequestInit = { method, headers: this.headers() };
    if (body !== undefined) init.body = JSON.stringify(body);
    const r = await fetch(this.base + path, init);
    const text = await r.text();
    let v: unknown = null;
    try {
      v = text ? JSON.parse(text) : null;
    } catch {
      v = null;
    }
    if (!r.ok) {
      const e = (v ?? {}) as Partial<ErrorBody>;
      throw new ApiError(r.status, e.error ?? `${r.status} ${r.statusText}`, e.field ?? undefined);
    }
    return v as T;
  }

  get<T>(path: string): Promise<T> {
    return this.request<T>("GET", path);
  }

  post<T>(path: string, body?: unknown): Promise<T> {
    return this.request<T>("POST", path, body ?? {});
  }

  /// A URL for a file download or an image, carrying no secret (images and files use fetch
  /// with the header when a token is set).
  async blobUrl(path: string): Promise<string> {
    const r = await fetch(this.base + path, { headers: this.headers() });
    if (!r.ok) throw new ApiError(r.status, `${r.status} ${r.statusText}`);
    return URL.createObjectURL(await r.blob());
  }

  /// The WebSocket's URL. The token travels as the `bearer.<token>` subprotocol (see
  /// `wsProtocols`), which the server echoes, so that it never appears in a URL or a log; a
  /// token that is not a valid subprotocol name falls back to the `token` query parameter.
  wsUrl(): string {
    const loc = typeof location !== "undefined" ? location : { protocol: "http:", host: "127.0.0.1" };
    const proto = loc.protocol === "https:" ? "wss:" : "ws:";
    const q = this.token && !subprotocolSafe(this.token) ? `?token=${encodeURIComponent(this.token)}` : "";
    return `${proto}//${loc.host}/api/ws${q}`;
  }

  wsProtocols(): string[] {
    return this.token && subprotocolSafe(this.token) ? [`bearer.${this.token}`] : [];
  }
}

/// RFC 6455 subprotocols are RFC 7230 tokens.
export function subprotocolSafe(t: string): boolean {
  return /^[!#$%&'*+.^_`|~0-9A-Za-z-]+$/.test(t);
}
