"""Frame assignment: every frame of a project gets up to ``overlap`` annotators.

:func:`rebalance_assignments` runs inside the caller's write transaction (it never commits), so
a membership change, a new video or a user's deactivation and the assignments that follow from
it are stored together or not at all.
"""

from __future__ import annotations

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.models import Frame, FrameAssignment, Label, Project, ProjectMember, User, Video
from app.policy import takes_assignments


def _require_transaction(session: Session) -> None:
    """Assignments are written only inside a :class:`app.db.write_transaction`."""
    if not session.info.get("write_depth", 0):
        raise RuntimeError("rebalance_assignments must run inside the caller's write_transaction")


def _annotators(session: Session, project: Project) -> list[int]:
    """Ids of the members who take assignments, by name."""
    users = session.scalars(select(User).join(ProjectMember, ProjectMember.user_id == User.id)
                            .where(ProjectMember.project_id == project.id).order_by(User.name))
    return [u.id for u in users if takes_assignments(u)]


def rebalance_projects_of(session: Session, user: User) -> None:
    """Inside the caller's write transaction: rebalance every project ``user`` is a member of (after their activation, deactivation
    or first password changed whether they :func:`take assignments <takes_assignments>`)."""
    ids = list(session.scalars(select(ProjectMember.project_id)
                               .where(ProjectMember.user_id == user.id)))
    for pid in ids:
        project = session.get(Project, pid)
        if project is not None:
            rebalance_assignments(session, project)


def rebalance_assignments(session: Session, project: Project) -> int:
    """Give every frame of the project up to ``overlap`` annotators, least-loaded first.

    Only members who :func:`take assignments <takes_assignments>` are assigned; assignments
    held by anyone else on the project's frames (label sources, e.g. from before this rule) are
    dropped (their labels stay).  Missing places are filled least-loaded first; then, while
    one annotator has two or more frames more than another, an assignment the busier one has
    not started (no label of theirs on that frame) moves to the idler one, so annotators who
    join later get their share.  A started assignment is never taken away, and no label is
    ever touched.  Returns the number of assignments added (moves included).

    Runs inside the caller's :class:`~app.db.write_transaction` and never commits
    (``RuntimeError`` outside one).
    """
    _require_transaction(session)
    session.flush()  # the caller's pending changes (a new member, a new video) count
    if session.get_bind().dialect.name == "postgresql":
        # one rebalance of a project at a time (two would insert the same assignment);
        # the (-1, project) key space is apart from the labels' (frame, annotator) locks
        session.execute(select(func.pg_advisory_xact_lock(-1, project.id)))
    annotators = _annotators(session, project)
    project_frames = select(Frame.id).join(Video).where(Video.project_id == project.id)
    frames = list(session.scalars(project_frames.order_by(Frame.id)))
    if not frames:
        return 0
    current: dict[int, set[int]] = {f: set() for f in frames}
    for fid, uid in session.execute(
            select(FrameAssignment.frame_id, FrameAssignment.user_id)
            .where(FrameAssignment.frame_id.in_(project_frames))):
        current[fid].add(uid)
    eligible = set(annotators)
    stale = {uid for users in current.values() for uid in users} - eligible
    if stale:
        session.execute(delete(FrameAssignment).where(
            FrameAssignment.user_id.in_(sorted(stale)),
            FrameAssignment.frame_id.in_(project_frames)))
        for users in current.values():
            users &= eligible
    if not annotators:
        return 0
    load = {u: 0 for u in annotators}
    for users in current.values():
        for u in users:
            load[u] += 1
    k = min(project.overlap, len(annotators))
    added: set[tuple[int, int]] = set()
    for fid in frames:
        have = current[fid]
        while len(have) < k:
            u = min((u for u in annotators if u not in have), key=lambda u: (load[u], u))
            have.add(u)
            load[u] += 1
            added.add((fid, u))
    removed = _even_out(session, project_frames, frames, current, load, added)
    for fid, uid in sorted(removed):
        session.execute(delete(FrameAssignment).where(FrameAssignment.frame_id == fid,
                                                      FrameAssignment.user_id == uid))
    session.add_all([FrameAssignment(frame_id=f, user_id=u) for f, u in sorted(added)])
    session.flush()
    return len(added)


def _even_out(session: Session, project_frames, frames: list[int],
              current: dict[int, set[int]], load: dict[int, int],
              added: set[tuple[int, int]]) -> set[tuple[int, int]]:
    """Move unstarted assignments from the busiest annotator to the idlest until no two loads
    differ by more than one (or nothing movable is left).  Updates ``current``, ``load`` and
    ``added`` in place; returns the stored assignments to delete."""
    if len(load) < 2 or max(load.values()) - min(load.values()) <= 1:
        return set()
    started = {(f, u) for f, u in session.execute(
        select(Label.frame_id, Label.annotator_id).where(Label.frame_id.in_(project_frames))
        .distinct())}
    # each annotator's movable frames, latest first (they keep the frames in front of them)
    movable = {u: [f for f in reversed(frames) if u in current[f] and (f, u) not in started]
               for u in load}
    removed: set[tuple[int, int]] = set()
    while True:
        move = None
        for donor in sorted(load, key=lambda u: (-load[u], u)):
            for taker in sorted(load, key=lambda u: (load[u], u)):
                if load[donor] - load[taker] < 2:
                    break
                fid = next((f for f in movable[donor] if taker not in current[f]), None)
                if fid is not None:
                    move = donor, taker, fid
                    break
            if move is not None:
                break
        if move is None:
            return removed
        donor, taker, fid = move
        movable[donor].remove(fid)
        current[fid].discard(donor)
        current[fid].add(taker)
        load[donor] -= 1
        load[taker] += 1
        if (fid, donor) in added:
            added.discard((fid, donor))
        else:
            removed.add((fid, donor))
        added.add((fid, taker))


def progress(session: Session, project: Project, user: User) -> dict[str, int]:
    """``{"done", "assigned"}``: assigned frames where ``user`` has labelled every grid cell."""
    assigned = select(Frame.id, Frame.rows, Frame.cols).join(
        FrameAssignment, FrameAssignment.frame_id == Frame.id).join(Video).where(
        Video.project_id == project.id, FrameAssignment.user_id == user.id).subquery()
    counts = (select(Label.frame_id, func.count().label("n")).where(Label.annotator_id == user.id)
              .group_by(Label.frame_id).subquery())
    rows = session.execute(select(assigned.c.id, assigned.c.rows * assigned.c.cols, counts.c.n)
                           .outerjoin(counts, counts.c.frame_id == assigned.c.id)).all()
    done = sum(1 for _, total, n in rows if n is not None and n >= total)
    return {"done": done, "assigned": len(rows)}


def assigned_ids(session: Session, user: User, frame_ids: list[int]) -> set[int]:
    """The ids among ``frame_ids`` of the frames assigned to ``user``."""
    if not frame_ids:
        return set()
    return set(session.scalars(select(FrameAssignment.frame_id).where(
        FrameAssignment.user_id == user.id, FrameAssignment.frame_id.in_(frame_ids))))
