"""Projects, membership, visibility and frame assignment (overlap k)."""

from __future__ import annotations

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.db import write_transaction
from app.errors import Conflict, Forbidden, Invalid, NotFound
from app.models import Frame, FrameAssignment, Label, Project, ProjectMember, User, Video
from app.services.users import check_name
from monoobs.labels import ANNOTATION_LABELS, LABEL_NAMES

DEFAULT_LABEL_SET = [LABEL_NAMES[c] for c in ANNOTATION_LABELS]
#: annotation-page key and colour of each label
LABEL_KEYS = {"wall": "1", "floor": "2", "ceiling": "3", "object": "4"}
LABEL_COLORS = {"wall": "#4f7bd9", "floor": "#3fae5a", "ceiling": "#e0b43a", "object": "#d9463e"}


def label_set_info(project: Project) -> list[dict]:
    """The project's labels as ``{code, name, key, color}`` (the annotation page's legend)."""
    from monoobs.labels import NAME_TO_LABEL

    return [{"code": NAME_TO_LABEL[n], "name": n, "key": LABEL_KEYS[n], "color": LABEL_COLORS[n]}
            for n in project.label_set]


def check_label_set(names: list[str] | None) -> list[str]:
    if names is None:
        return list(DEFAULT_LABEL_SET)
    bad = [n for n in names if n not in DEFAULT_LABEL_SET]
    if bad or not names:
        raise Invalid(f"label set must be a non-empty subset of {DEFAULT_LABEL_SET}, got {names!r}")
    return [n for n in DEFAULT_LABEL_SET if n in names]  # key order, no duplicates


def create_project(session: Session, name: str, *, label_set: list[str] | None = None,
                   cell_size: int = 80, every: int = 50, overlap: int = 1,
                   blind: bool = True) -> Project:
    check_name(name, "project name")
    labels = check_label_set(label_set)
    for what, v, hi in (("cell_size", cell_size, 4096), ("every", every, 100_000),
                        ("overlap", overlap, 1000)):
        if not isinstance(v, int) or not 1 <= v <= hi:
            raise Invalid(f"{what} must be an integer in 1..{hi}, got {v!r}")
    with write_transaction(session):
        if session.scalar(select(Project.id).where(Project.name == name)) is not None:
            raise Conflict(f"a project named {name!r} exists")
        project = Project(name=name, label_set=labels, cell_size=cell_size, every=every,
                          overlap=overlap, blind=blind)
        session.add(project)
        session.flush()
    return project


def update_project(session: Session, project: Project, *, overlap: int | None = None,
                   blind: bool | None = None, every: int | None = None) -> Project:
    with write_transaction(session):
        project = session.merge(project)
        if overlap is not None:
            if not 1 <= overlap <= 1000:
                raise Invalid(f"overlap must be in 1..1000, got {overlap}")
            project.overlap = overlap
        if blind is not None:
            project.blind = blind
        if every is not None:
            if not 1 <= every <= 100_000:
                raise Invalid(f"every must be in 1..100000, got {every}")
            project.every = every
    rebalance_assignments(session, project)
    return project


def get_by_name(session: Session, name: str) -> Project:
    project = session.scalar(select(Project).where(Project.name == name))
    if project is None:
        raise NotFound(f"no project named {name!r}")
    return project


def is_member(session: Session, project_id: int, user_id: int) -> bool:
    return session.get(ProjectMember, (project_id, user_id)) is not None


def can_see(session: Session, user: User, project: Project) -> bool:
    return user.role == "admin" or is_member(session, project.id, user.id)


def visible_projects(session: Session, user: User) -> list[Project]:
    q = select(Project).order_by(Project.name)
    if user.role != "admin":
        q = q.join(ProjectMember, ProjectMember.project_id == Project.id).where(
            ProjectMember.user_id == user.id)
    return list(session.scalars(q))


def get_visible(session: Session, user: User, project_id: int) -> Project:
    """The project if ``user`` may see it; 404 otherwise (its existence is not revealed)."""
    project = session.get(Project, project_id)
    if project is None or not can_see(session, user, project):
        raise NotFound(f"project {project_id} not found")
    return project


def require_admin(user: User) -> None:
    if user.role != "admin":
        raise Forbidden("this needs the admin role")


def members(session: Session, project: Project) -> list[User]:
    return list(session.scalars(
        select(User).join(ProjectMember, ProjectMember.user_id == User.id)
        .where(ProjectMember.project_id == project.id).order_by(User.name)))


def add_member(session: Session, project: Project, user: User) -> None:
    with write_transaction(session):
        if session.get(ProjectMember, (project.id, user.id)) is None:
            session.add(ProjectMember(project_id=project.id, user_id=user.id))
    rebalance_assignments(session, project)


def remove_member(session: Session, project: Project, user: User) -> None:
    with write_transaction(session):
        session.execute(delete(ProjectMember).where(ProjectMember.project_id == project.id,
                                                    ProjectMember.user_id == user.id))
        frame_ids = select(Frame.id).join(Video).where(Video.project_id == project.id)
        session.execute(delete(FrameAssignment).where(FrameAssignment.user_id == user.id,
                                                      FrameAssignment.frame_id.in_(frame_ids)))
    rebalance_assignments(session, project)


def takes_assignments(user: User) -> bool:
    """Whether frames are assigned to ``user``: active annotators who can log in.

    A user without a password (``password_hash`` empty) is a label source, not a person: the
    ``synth`` annotator of ``serve --demo``, the annotator a labelled-set import creates.
    Their labels count in exports and consensus, but they never take an assignment, so they
    cannot fill the ``overlap`` places of a frame ahead of the people who annotate it.
    A deactivated annotator's frames go to the others (their labels stay).
    """
    return user.role == "annotator" and bool(user.password_hash) and bool(user.is_active)


def rebalance_projects_of(session: Session, user: User) -> None:
    """Rebalance every project ``user`` is a member of (after their activation, deactivation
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
    """
    with write_transaction(session):
        if session.get_bind().dialect.name == "postgresql":
            # one rebalance of a project at a time (two would insert the same assignment);
            # the (-1, project) key space is apart from the labels' (frame, annotator) locks
            session.execute(select(func.pg_advisory_xact_lock(-1, project.id)))
        annotators = [u.id for u in members(session, project) if takes_assignments(u)]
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
