"""The web app's commands in ``monoobs``: ``serve``, ``db upgrade|backup|restore``, ``user add|passwd|deactivate|activate``,
``token create|list|revoke``, ``project ...`` (``create``, ``add-member``, ``add-video``,
``import-set``, ``delete``, ``export-masks``).

The library's CLI finds this module through the entry point ``monoobs.commands`` (``app =
"app.cli:register"`` in ``pyproject.toml``), so ``monoobs`` itself never imports ``app``.
Every command takes ``--data DIR`` (default ``$MONOOBS_DATA_DIR`` or ``./monoobs-data``); the
database is the SQLite file in it unless ``MONOOBS_DATABASE_URL`` names another.  Service
errors (:class:`app.errors.AppError`) become :class:`monoobs.cli.CLIError` (one line, exit 2).
"""

from __future__ import annotations

import argparse
import contextlib
import secrets
import sys
from pathlib import Path

from app.constants import DEFAULT_EVERY, DEFAULT_OVERLAP, ROLES
from monoobs.cli import CLIError
from monoobs.grid import DEFAULT_CELL_SIZE


def _data_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", metavar="DIR", default=None,
                   help="data directory (database, uploads, frames); default $MONOOBS_DATA_DIR "
                        "or ./monoobs-data")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the web app (uvicorn)",
                       description="Apply the migrations and serve the web app.")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--demo", action="store_true",
                   help="create a demo project from a synthetic video and an admin account "
                        "(its password is printed once)")
    p.add_argument("--demo-frames", type=int, default=250, help=argparse.SUPPRESS)
    p.add_argument("--log-level", default="info")
    _data_arg(p)
    p.set_defaults(func=run_serve)

    db = sub.add_parser("db", help="database maintenance").add_subparsers(dest="db_cmd",
                                                                        metavar="COMMAND")
    up = db.add_parser("upgrade", help="apply the Alembic migrations (alembic upgrade head)")
    up.add_argument("revision", nargs="?", default="head")
    _data_arg(up)
    up.set_defaults(func=run_db_upgrade)

    bk = db.add_parser("backup", help="copy the SQLite database to OUT while the server runs "
                                      "(SQLite's online backup; PostgreSQL: use pg_dump)",
                       description="Copy the SQLite database to OUT with SQLite's online backup "
                                   "API (safe while the server writes); the copy is written "
                                   "under a temp name and renamed, so OUT is never half-"
                                   "written.  For PostgreSQL use pg_dump (the command is "
                                   "printed).")
    bk.add_argument("out", type=Path, metavar="OUT")
    bk.add_argument("--force", action="store_true", help="replace OUT if it exists")
    _data_arg(bk)
    bk.set_defaults(func=run_db_backup)
    rs = db.add_parser("restore", help="replace the SQLite database with a backup (stop the "
                                       "server first)",
                       description="Replace the data directory's SQLite database with the "
                                   "backup IN (checked first; written under a temp name and "
                                   "renamed).  Stop the server first.  The uploads/ and "
                                   "frames/ folders are not in the database: copy them with "
                                   "it.  For PostgreSQL use pg_restore.")
    rs.add_argument("source", type=Path, metavar="IN")
    rs.add_argument("--force", action="store_true",
                    help="replace an existing database (its labels are lost)")
    _data_arg(rs)
    rs.set_defaults(func=run_db_restore)

    user = sub.add_parser("user", help="accounts").add_subparsers(dest="user_cmd", metavar="COMMAND")
    add = user.add_parser("add", help="create an account (prints a generated password unless "
                                      "--password-stdin)")
    add.add_argument("name")
    add.add_argument("--role", choices=ROLES, required=True)
    add.add_argument("--password-stdin", action="store_true",
                     help="read the password from the first line of stdin")
    _data_arg(add)
    add.set_defaults(func=run_user_add)
    pw = user.add_parser("passwd", help="set an account's password (prompts twice, or "
                                        "--password-stdin); its browser sessions are logged out",
                         description="Set the password of account NAME (also gives a label "
                                     "source a log-in).  Its browser sessions are logged out; "
                                     "its API tokens are kept (monoobs token revoke).  Without "
                                     "--password-stdin the password is asked twice on the "
                                     "terminal (not echoed).")
    pw.add_argument("name")
    pw.add_argument("--password-stdin", action="store_true",
                    help="read the password from the first line of stdin")
    _data_arg(pw)
    pw.set_defaults(func=run_user_passwd)
    for verb, text in (("deactivate", "stop an account at once: its browser sessions and API "
                                      "tokens are revoked, log-in is refused"),
                       ("activate", "allow a deactivated account to log in again (its old "
                                    "sessions and tokens stay revoked)")):
        ua = user.add_parser(verb, help=text, description=text[0].upper() + text[1:] + ".")
        ua.add_argument("name")
        _data_arg(ua)
        ua.set_defaults(func=run_user_set_active, active=verb == "activate")

    token = sub.add_parser("token", help="API tokens").add_subparsers(dest="token_cmd",
                                                                     metavar="COMMAND")
    tc = token.add_parser("create", help="create an API token for a user and print it")
    tc.add_argument("name", help="user name")
    tc.add_argument("--label", default="cli", help="a note stored with the token")
    _data_arg(tc)
    tc.set_defaults(func=run_token_create)
    tl = token.add_parser("list", help="list API tokens (id, user, label, created, revoked)")
    tl.add_argument("name", nargs="?", help="only this user's tokens")
    _data_arg(tl)
    tl.set_defaults(func=run_token_list)
    tr = token.add_parser("revoke", help="revoke API tokens by id (see token list); requests "
                                         "carrying them are refused at once")
    tr.add_argument("ids", nargs="+", type=int, metavar="ID")
    _data_arg(tr)
    tr.set_defaults(func=run_token_revoke)

    proj = sub.add_parser("project", help="projects (headless set-up)").add_subparsers(
        dest="project_cmd", metavar="COMMAND")
    pc = proj.add_parser("create", help="create a project")
    pc.add_argument("name")
    pc.add_argument("--every", type=int, default=DEFAULT_EVERY,
                    help=f"sampling step N (default {DEFAULT_EVERY})")
    pc.add_argument("--overlap", type=int, default=DEFAULT_OVERLAP,
                    help=f"annotators per frame (default {DEFAULT_OVERLAP})")
    pc.add_argument("--cell-size", type=int, default=DEFAULT_CELL_SIZE)
    pc.add_argument("--open", action="store_true", help="not blind: annotators see each other's labels")
    _data_arg(pc)
    pc.set_defaults(func=run_project_create)

    pm = proj.add_parser("add-member", help="add users to a project")
    pm.add_argument("project")
    pm.add_argument("users", nargs="+")
    _data_arg(pm)
    pm.set_defaults(func=run_project_add_member)

    pv = proj.add_parser("add-video", help="add a video file or image folder to a project")
    pv.add_argument("project")
    pv.add_argument("source", type=Path)
    pv.add_argument("--every", type=int, default=None)
    _data_arg(pv)
    pv.set_defaults(func=run_project_add_video)

    pi = proj.add_parser("import-set", help="import a labelled set (SET/images, SET/masks) with "
                                            "its masks as one annotator's labels")
    pi.add_argument("project")
    pi.add_argument("set_dir", type=Path)
    pi.add_argument("--annotator", required=True, help="whose labels the masks become")
    _data_arg(pi)
    pi.set_defaults(func=run_project_import_set)

    pd = proj.add_parser("delete", help="delete a project with its videos, labels, jobs, models "
                                         "and files (accounts stay)",
                         description="Delete project NAME: its videos (frames, labels, label "
                                     "history, assignments, gold labels, predictions), jobs, "
                                     "models and memberships in one transaction, then their "
                                     "files.  Refused while one of its jobs is queued or "
                                     "running.  Needs --yes.")
    pd.add_argument("project")
    pd.add_argument("--video", type=int, metavar="ID", default=None,
                    help="delete only this video of the project")
    pd.add_argument("--yes", action="store_true", help="really delete (nothing is undone)")
    _data_arg(pd)
    pd.set_defaults(func=run_project_delete)

    pe = proj.add_parser("export-masks", help="write labels as a labelled set (images/, masks/) "
                                              "for monoobs train")
    pe.add_argument("project")
    pe.add_argument("out", type=Path)
    who = pe.add_mutually_exclusive_group(required=True)
    who.add_argument("--annotator")
    who.add_argument("--consensus", action="store_true",
                     help="per-cell majority of annotators (ties: object; gold labels override)")
    pe.add_argument("--min-votes", type=int, default=None, metavar="K",
                    help="with --consensus: votes the winner needs (default 2 when the "
                         "project's overlap is 2 or more, else 1)")
    _data_arg(pe)
    pe.set_defaults(func=run_project_export_masks)


# -- helpers --------------------------------------------------------------------------------------
def _settings(args: argparse.Namespace):
    from app.config import Settings

    if getattr(args, "data", None):
        return Settings(data_dir=Path(args.data))
    return Settings()


@contextlib.contextmanager
def _opened(args: argparse.Namespace, *, migrate: bool = True):
    """``(settings, session)`` on the (migrated) database; closed and disposed on exit."""
    from app.db import make_engine, make_session_factory
    from app.migrate import upgrade

    settings = _settings(args)
    if migrate:
        upgrade(settings)
    engine = make_engine(settings)
    session = make_session_factory(engine)()
    try:
        yield settings, session
    finally:
        session.close()
        engine.dispose()


def _app_errors():
    from app.errors import AppError

    return AppError


def _run_service(fn, *a, **kw):
    try:
        return fn(*a, **kw)
    except _app_errors() as exc:
        raise CLIError(exc.detail) from None


# -- commands -------------------------------------------------------------------------------------
def run_db_upgrade(args: argparse.Namespace) -> int:
    from app.migrate import upgrade

    settings = _settings(args)
    upgrade(settings, args.revision)
    print(f"database at {settings.db_url.split('@')[-1]} is at revision {args.revision}")
    return 0


def _sqlite_path(settings, verb: str) -> Path:
    """The SQLite file of ``settings``; ``CLIError`` naming pg_dump/pg_restore otherwise."""
    from sqlalchemy.engine import make_url

    url = make_url(settings.db_url)
    if not settings.is_sqlite:
        plain = url.set(drivername="postgresql").render_as_string(hide_password=True)
        tool = ("pg_dump --format=custom --file OUT" if verb == "backup"
                else "pg_restore --clean --if-exists --dbname")
        raise CLIError(f"db {verb} is for SQLite; this database is PostgreSQL: run "
                       f"`{tool} '{plain}'`" + (" IN" if verb == "restore" else ""))
    if not url.database or url.database == ":memory:":
        raise CLIError(f"db {verb}: the database is not a SQLite file")
    return Path(url.database)


def _sqlite_copy(source: Path, target: Path) -> None:
    """Copy the database ``source`` to ``target`` with SQLite's online backup API (a
    consistent snapshot even while another process writes), via a temp file in ``target``'s
    folder that is checked (``PRAGMA integrity_check``) and then renamed onto ``target``."""
    import os
    import sqlite3
    import uuid

    tmp = target.with_name(f".{target.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        # one step (pages=-1): a single read transaction, so a consistent snapshot; in WAL mode
        # the server's writers go on meanwhile
        src = sqlite3.connect(source, timeout=30)
        try:
            dst = sqlite3.connect(tmp)
            try:
                src.backup(dst)
                dst.execute("PRAGMA journal_mode=DELETE")  # one self-contained file
                ok = dst.execute("PRAGMA integrity_check").fetchone()[0]
            finally:
                dst.close()
        finally:
            src.close()
        if ok != "ok":
            raise CLIError(f"{source}: the copy failed its integrity check: {ok}")
        os.replace(tmp, target)
    except sqlite3.DatabaseError as exc:
        raise CLIError(f"{source}: not a readable SQLite database ({exc})") from None
    finally:
        tmp.unlink(missing_ok=True)


def run_db_backup(args: argparse.Namespace) -> int:
    """``monoobs db backup OUT``: a consistent copy of the SQLite database while it is in use."""
    settings = _settings(args)
    source = _sqlite_path(settings, "backup")
    out = args.out
    if not source.is_file():
        raise CLIError(f"no database at {source}: nothing to back up")
    if out.is_dir():
        raise CLIError(f"{out} is a folder: give the backup's file name, e.g. {out}/monoobs.sqlite3")
    if not out.parent.is_dir():
        raise CLIError(f"{out.parent}: no such folder")
    if out.exists() and not args.force:
        raise CLIError(f"{out} exists: pass --force to replace it")
    if out.resolve() == source.resolve():
        raise CLIError(f"{out} is the database itself")
    _sqlite_copy(source, out)
    print(f"backed up {source} to {out} ({out.stat().st_size} bytes)")
    return 0


def run_db_restore(args: argparse.Namespace) -> int:
    """``monoobs db restore IN``: replace the (stopped) server's SQLite database by a backup."""
    import sqlite3

    settings = _settings(args)
    target = _sqlite_path(settings, "restore")
    source = args.source
    if not source.is_file():
        raise CLIError(f"{source}: no such file")
    try:
        conn = sqlite3.connect(source)
        try:
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master")}
        finally:
            conn.close()
    except sqlite3.DatabaseError:
        raise CLIError(f"{source}: not a SQLite database") from None
    if "alembic_version" not in tables:
        raise CLIError(f"{source}: not a monoobs database (no alembic_version table)")
    if target.exists() and not args.force:
        raise CLIError(f"{target} exists: stop the server and pass --force to replace it "
                       f"(its current contents are lost)")
    target.parent.mkdir(parents=True, exist_ok=True)
    _sqlite_copy(source, target)
    for stale in ("-wal", "-shm", "-journal"):  # the replaced database's, not the backup's
        Path(f"{target}{stale}").unlink(missing_ok=True)
    print(f"restored {source} to {target}; `monoobs serve` applies any newer migrations")
    return 0


def run_user_add(args: argparse.Namespace) -> int:
    from app.users import service as user_svc

    generated = not args.password_stdin
    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
        if not password:
            raise CLIError("no password on stdin")
    else:
        password = secrets.token_urlsafe(12)
    with _opened(args) as (settings, session):
        user = _run_service(user_svc.create_user, session, args.name, args.role, password)
    print(f"created {user.role} {user.name!r}")
    if generated:
        print(f"password (shown once): {password}")
    return 0


def _read_new_password(args: argparse.Namespace) -> str:
    """The new password: stdin's first line with ``--password-stdin``, else asked twice on the
    terminal; ``CLIError`` when there is no terminal to ask on or the two differ."""
    import getpass

    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
        if not password:
            raise CLIError("no password on stdin")
        return password
    if not sys.stdin.isatty():
        raise CLIError("stdin is not a terminal: pass --password-stdin and the password on "
                       "stdin's first line")
    password = getpass.getpass(f"new password for {args.name}: ")
    if getpass.getpass("again: ") != password:
        raise CLIError("the two passwords differ; nothing was changed")
    return password


def run_user_passwd(args: argparse.Namespace) -> int:
    """``monoobs user passwd NAME``: set a password and log the account's browsers out."""
    from app.users import service as user_svc

    password = _read_new_password(args)
    with _opened(args) as (settings, session):
        user = _run_service(user_svc.require_by_name, session, args.name)
        revoked = _run_service(user_svc.set_password, session, user, password,
                               revoke_sessions=True)
    print(f"password of {args.name!r} changed; {revoked} browser session(s) logged out "
          f"(API tokens kept)")
    return 0


def run_token_create(args: argparse.Namespace) -> int:
    from app.users import service as user_svc

    with _opened(args) as (settings, session):
        user = _run_service(user_svc.require_by_name, session, args.name)
        token = _run_service(user_svc.create_token, session, user, args.label)
    print(token)
    return 0


def run_user_set_active(args: argparse.Namespace) -> int:
    from app.users import service as user_svc

    with _opened(args) as (settings, session):
        user = _run_service(user_svc.require_by_name, session, args.name)
        _run_service(user_svc.set_active, session, user, args.active)
    if args.active:
        print(f"activated {args.name!r} (log in again; old sessions and tokens stay revoked)")
    else:
        print(f"deactivated {args.name!r}: its sessions and API tokens are revoked")
    return 0


def run_token_list(args: argparse.Namespace) -> int:
    from app.users import service as user_svc

    with _opened(args) as (settings, session):
        owner = _run_service(user_svc.require_by_name, session, args.name) if args.name else None
        rows = [(t.id, t.user.name, t.name, t.created_at, t.revoked_at)
                for t in user_svc.list_tokens(session, owner)]
    print(f"{'id':>5}  {'user':<20} {'label':<20} {'created':<20} revoked")
    for tid, user, label, created, revoked in rows:
        print(f"{tid:>5}  {user:<20} {label or '-':<20} {created:%Y-%m-%d %H:%M:%S}  "
              f"{'-' if revoked is None else f'{revoked:%Y-%m-%d %H:%M:%S}'}")
    return 0


def run_token_revoke(args: argparse.Namespace) -> int:
    from app.users import service as user_svc

    with _opened(args) as (settings, session):
        tokens = [_run_service(user_svc.require_token, session, i) for i in args.ids]
        for t in tokens:
            _run_service(user_svc.revoke_token, session, t)
            print(f"revoked token {t.id} of {t.user.name!r}")
    return 0


def run_project_create(args: argparse.Namespace) -> int:
    from app.projects import service as project_svc

    with _opened(args) as (settings, session):
        p = _run_service(project_svc.create_project, session, args.name, every=args.every,
                         overlap=args.overlap, cell_size=args.cell_size, blind=not args.open)
    print(f"created project {p.name!r} (id {p.id})")
    return 0


def run_project_add_member(args: argparse.Namespace) -> int:
    from app.projects import service as project_svc
    from app.users import service as user_svc

    with _opened(args) as (settings, session):
        project = _run_service(project_svc.get_by_name, session, args.project)
        for name in args.users:
            user = _run_service(user_svc.require_by_name, session, name)
            _run_service(project_svc.add_member, session, project, user)
            print(f"added {name!r} to {project.name!r}")
    return 0


def run_project_add_video(args: argparse.Namespace) -> int:
    from app.projects import service as project_svc
    from app.videos import service as video_svc

    if not args.source.exists():
        raise CLIError(f"{args.source}: no such file or folder")
    with _opened(args) as (settings, session):
        project = _run_service(project_svc.get_by_name, session, args.project)
        v = _run_service(video_svc.ingest_folder, session, settings, project, args.source,
                         display_name=args.source.name, every=args.every,
                         kind="images" if args.source.is_dir() else "video")
        n = len(video_svc.video_frames(session, v))
    print(f"added video {v.id} ({v.frame_count} frames, {n} sampled) to {args.project!r}")
    return 0


def run_project_import_set(args: argparse.Namespace) -> int:
    from app.exports import service as export_svc
    from app.projects import service as project_svc

    with _opened(args) as (settings, session):
        project = _run_service(project_svc.get_by_name, session, args.project)
        v = _run_service(export_svc.import_labelled_set, session, settings, project, args.set_dir,
                         annotator_name=args.annotator)
    print(f"imported {v.frame_count} frames of {args.set_dir} as video {v.id}, "
          f"labels by {args.annotator!r}")
    return 0


def run_project_delete(args: argparse.Namespace) -> int:
    """``monoobs project delete NAME [--video ID] --yes``."""
    from app.projects import service as project_svc
    from app.videos import deletion

    if not args.yes:
        raise CLIError("deleting cannot be undone: pass --yes")
    with _opened(args) as (settings, session):
        project = _run_service(project_svc.get_by_name, session, args.project)
        if args.video is not None:
            from app.models import Video

            video = session.get(Video, args.video)
            if video is None or video.project_id != project.id:
                raise CLIError(f"project {args.project!r} has no video {args.video}")
            result = _run_service(deletion.delete_video, session, settings, args.video)
            what = f"video {args.video} of {args.project!r}"
        else:
            result = _run_service(deletion.delete_project, session, settings, project.id)
            what = f"project {args.project!r}"
    counts = ", ".join(f"{n} {table}" for table, n in result.rows.items() if n)
    print(f"deleted {what}: {counts}; {len(result.files) - len(result.file_errors)} files or "
          f"folders removed")
    for error in result.file_errors:
        print(f"could not remove {error}", file=sys.stderr)
    return 1 if result.file_errors else 0


def run_project_export_masks(args: argparse.Namespace) -> int:
    from app.exports import service as export_svc
    from app.projects import service as project_svc
    from app.users import service as user_svc

    with _opened(args) as (settings, session):
        project = _run_service(project_svc.get_by_name, session, args.project)
        who = None if args.consensus else _run_service(user_svc.require_by_name, session,
                                                       args.annotator)
        n = _run_service(export_svc.write_mask_set, session, settings, project, args.out,
                         annotator=who, consensus=args.consensus, min_votes=args.min_votes)
    print(f"wrote {n} masks to {args.out}")
    return 0


def run_serve(args: argparse.Namespace) -> int:
    """``monoobs serve``.  The name matters: :func:`monoobs.cli.main` leaves SIGTERM to uvicorn
    for a command function named ``run_serve``."""
    import uvicorn

    from app.db import make_engine, make_session_factory
    from app.demo.service import DEMO_ADMIN, create_demo
    from app.main import create_app
    from app.migrate import upgrade

    settings = _settings(args)
    upgrade(settings)
    if args.demo:
        engine = make_engine(settings)
        session = make_session_factory(engine)()
        try:
            password = _run_service(create_demo, settings, session, frames=args.demo_frames)
        finally:
            session.close()
            engine.dispose()
        if password:
            print(f"demo admin account: user {DEMO_ADMIN!r}, password (shown once): {password}",
                  flush=True)
        else:
            print(f"demo: the {DEMO_ADMIN!r} account exists already (password not shown again; "
                  f"reset with `monoobs user passwd {DEMO_ADMIN}`)", flush=True)
    app = create_app(settings, migrate=False)
    print(f"monoobs serving http://{args.host}:{args.port}/ (data in {settings.data_dir})",
          flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level)
    return 0
