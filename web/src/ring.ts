// Fixed-capacity ring buffers for live plots: pushing past capacity drops the oldest values,
// so memory stays bounded however long a run lasts.

export class Ring {
  private buf: Float64Array;
  private start = 0;
  private len = 0;

  constructor(readonly capacity: number) {
    if (!(capacity > 0)) throw new Error("ring capacity must be positive");
    this.buf = new Float64Array(capacity);
  }

  get length(): number {
    return this.len;
  }

  push(v: number): void {
    const end = (this.start + this.len) % this.capacity;
    this.buf[end] = v;
    if (this.len < this.capacity) this.len++;
    else this.start = (this.start + 1) % this.capacity;
  }

  /// The i-th oldest value.
  at(i: number): number {
    if (i < 0 || i >= this.len) throw new RangeError(`index ${i} outside 0..${this.len}`);
    return this.buf[(this.start + i) % this.capacity] as number;
  }

  toArray(): number[] {
    const out = new Array<number>(this.len);
    for (let i = 0; i < this.len; i++) out[i] = this.buf[(this.start + i) % this.capacity] as number;
    return out;
  }

  clear(): void {
    this.start = 0;
    this.len = 0;
  }
}

/// An x column and named y columns sharing one capacity (uPlot's data layout).
export class SeriesSet {
  readonly x: Ring;
  readonly ys: Ring[];

  constructor(capacity: number, readonly names: readonly string[]) {
    this.x = new Ring(capacity);
    this.ys = names.map(() => new Ring(capacity));
  }

  push(x: number, ys: readonly number[]): void {
    if (ys.length !== this.ys.length) throw new Error(`expected ${this.ys.length} values, got ${ys.length}`);
    this.x.push(x);
    ys.forEach((v, i) => (this.ys[i] as Ring).push(v));
  }

  get length(): number {
    return this.x.length;
  }

  columns(): number[][] {
    return [this.x.toArray(), ...this.ys.map((r) => r.toArray())];
  }

  clear(): void {
    this.x.clear();
    this.ys.forEach((r) => r.clear());
  }
}
