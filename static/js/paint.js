// Grid painting: the cell model of one frame and the strokes that change it.
//
// `GridPainter` holds one value per cell (a label name or null) and turns pointer samples into
// strokes: `begin(value)`, then `to([row, col])` for each sample (or `to(null)` when the
// pointer is off the grid), then `end()`, which returns the stroke's changes
// `[{row, col, before, after}]` (each cell once; a cell that already had the value is not a
// change).  Between two samples every cell on the straight line is painted, so a fast drag
// leaves no gap.  `onChange(index, value)` is called for every cell that changes, so a view
// (the FrameViewer) can follow.

/** Cells on the straight line from `a` to `b` (inclusive), 8-connected (Bresenham). */
export function cellLine([r0, c0], [r1, c1]) {
  const out = [];
  const dr = Math.abs(r1 - r0);
  const dc = Math.abs(c1 - c0);
  const sr = r0 < r1 ? 1 : -1;
  const sc = c0 < c1 ? 1 : -1;
  let err = dc - dr;
  let r = r0;
  let c = c0;
  for (;;) {
    out.push([r, c]);
    if (r === r1 && c === c1) break;
    const e2 = 2 * err;
    if (e2 > -dr) {
      err -= dr;
      c += sc;
    }
    if (e2 < dc) {
      err += dc;
      r += sr;
    }
  }
  return out;
}

export class GridPainter {
  constructor({ rows, cols, onChange = () => {} }) {
    this.rows = rows;
    this.cols = cols;
    this.onChange = onChange;
    this.cells = new Array(rows * cols).fill(null);
    this.stroke = null; // {value, changes: Map(index -> change), last: [r, c] | null}
  }

  get labelled() {
    return this.cells.filter((v) => v !== null).length;
  }

  get complete() {
    return this.cells.every((v) => v !== null);
  }

  inside(row, col) {
    return row >= 0 && row < this.rows && col >= 0 && col < this.cols;
  }

  set(i, value) {
    if (this.cells[i] === value) return;
    this.cells[i] = value;
    this.onChange(i, value);
  }

  /** Adopt a list of `{row, col, label}` (the server's cells); cells not listed become empty. */
  adopt(list) {
    const next = new Array(this.rows * this.cols).fill(null);
    for (const cell of list) {
      if (this.inside(cell.row, cell.col)) next[cell.row * this.cols + cell.col] = cell.label ?? null;
    }
    next.forEach((value, i) => this.set(i, value));
  }

  /** Put the cells of `changes` to their `side` ("before" or "after") value. */
  applyChanges(changes, side) {
    for (const ch of changes) this.set(ch.row * this.cols + ch.col, ch[side]);
  }

  /** The changes that would paint `list` (`{row, col, label}`, null labels skipped) here. */
  changesFor(list) {
    const out = [];
    for (const cell of list) {
      if (cell.label == null || !this.inside(cell.row, cell.col)) continue;
      const i = cell.row * this.cols + cell.col;
      if (this.cells[i] !== cell.label) out.push({ row: cell.row, col: cell.col, before: this.cells[i], after: cell.label });
    }
    return out;
  }

  get painting() {
    return this.stroke !== null;
  }

  /** Cells changed by the stroke in progress (0 without one). */
  get strokeSize() {
    return this.stroke ? this.stroke.changes.size : 0;
  }

  begin(value) {
    this.stroke = { value, changes: new Map(), last: null };
  }

  to(hit) {
    const stroke = this.stroke;
    if (!stroke) return;
    if (!hit) {
      stroke.last = null;
      return;
    }
    for (const [r, c] of cellLine(stroke.last || hit, hit)) this.paint(r, c);
    stroke.last = hit;
  }

  paint(r, c) {
    const i = r * this.cols + c;
    const { changes, value } = this.stroke;
    if (changes.has(i) || this.cells[i] === value) return;
    changes.set(i, { row: r, col: c, before: this.cells[i], after: value });
    this.set(i, value);
  }

  /** Finish the stroke: its changes, or null when it changed nothing. */
  end() {
    const stroke = this.stroke;
    this.stroke = null;
    if (!stroke || !stroke.changes.size) return null;
    return [...stroke.changes.values()];
  }
}
