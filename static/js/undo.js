// Undo history of the annotation page: one entry per stroke.
//
// An entry is the list of changes a stroke made, each `{row, col, before, after}`; undoing it
// puts every cell back to `before`, redoing to `after`.  A new stroke drops the redo branch.

export class UndoHistory {
  constructor() {
    this.done = [];
    this.undone = [];
  }

  /** Record a finished stroke; forgets whatever was undone before it. */
  push(changes) {
    this.done.push(changes);
    this.undone = [];
  }

  /** The stroke to take back (moved to the redo side), or null. */
  undo() {
    const changes = this.done.pop();
    if (!changes) return null;
    this.undone.push(changes);
    return changes;
  }

  /** The stroke to make again (moved back to the undo side), or null. */
  redo() {
    const changes = this.undone.pop();
    if (!changes) return null;
    this.done.push(changes);
    return changes;
  }

  /** Forget everything (after the server refused a write: the history may be fiction). */
  clear() {
    this.done = [];
    this.undone = [];
  }

  get canUndo() {
    return this.done.length > 0;
  }

  get canRedo() {
    return this.undone.length > 0;
  }
}
