"""``dad3d annotate init|serve|export|quality``: the pin-based labelling tool
(``docs/annotate.md``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..defaults import SPLITS
from ..errors import InputError, UsageError
from ..extras import require

_CKPT_HELP = (
    "the network for pre-annotation: a dad3d train checkpoint or a shipped model's name "
    "(default: the shipped default model)"
)
_TRACK_HELP = "the annotation track (default main, the shared one)"


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 1 to 65535, got {value}")
    return value


def _track(text: str) -> str:
    import re

    if not re.fullmatch(r"[A-Za-z0-9_.\-]{1,64}", text):
        raise argparse.ArgumentTypeError(
            f"a track name is 1 to 64 letters, digits, '_', '.' or '-', got {text!r}"
        )
    return text


def register(sub: Any) -> None:
    p = sub.add_parser(
        "annotate",
        help="label photos by pinning the head model: a project, a local web app, export",
        description="Fit the head model to photos by pins in a browser, keep every edit in "
        "the project's SQLite store, export the fits as a DAD-3DHeads split and measure "
        "labellers' agreement (docs/annotate.md).",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    _register_init(verbs)
    _register_serve(verbs)
    _register_export(verbs)
    _register_quality(verbs)
    _register_team(verbs)


def _register_init(verbs: Any) -> None:
    i = verbs.add_parser(
        "init",
        help="make a project from photos (or add new photos to one), pre-annotated",
        description="Copy the photos into PROJECT/images (named by content: a photo already "
        "there is not added again), check each by decoding it (a bad file stops with its "
        "name, nothing written) and pre-annotate each new one with the network.",
    )
    i.add_argument("project", type=Path, help="the project folder (made if missing)")
    i.add_argument(
        "--images", type=Path, nargs="+", required=True, help="image files and/or folders"
    )
    i.add_argument(
        "--no-suggest", action="store_true", help="no pre-annotation (no network run; faster)"
    )
    i.add_argument("--checkpoint", help=_CKPT_HELP)
    i.add_argument(
        "--head-model",
        default="open",
        help="the head model to fit: open (default), flame:PATH or npz:PATH (fixed per project)",
    )
    _add_database(i, "keep a new project's store in this PostgreSQL database (empty, made "
                  "with createdb) instead of PROJECT/annotations.sqlite")  # fmt: skip
    i.set_defaults(func=run_init)


def _add_database(parser: Any, what: str) -> None:
    parser.add_argument(
        "--database",
        metavar="URL",
        help=f"postgresql://USER@HOST[:PORT]/DBNAME: {what}. The password is never stored: "
        "give it by PGPASSWORD, ~/.pgpass, a libpq service file or DAD3D_DATABASE_URL "
        "(docs/annotate.md)",
    )


#: the shortest ``--token`` accepted (``secrets.token_urlsafe(24)``, what serve makes, has 32)
MIN_TOKEN_LENGTH = 16


def _token(text: str) -> str:
    """A ``--token``: an empty or short one (an unset ``"$VAR"``) would leave the server open."""
    if len(text) < MIN_TOKEN_LENGTH or text.strip() != text or not text.isprintable():
        raise argparse.ArgumentTypeError(
            f"a token is at least {MIN_TOKEN_LENGTH} printable characters without surrounding "
            f"spaces, got {len(text)} characters (leave --token out to have one made)"
        )
    return text


def _register_serve(verbs: Any) -> None:
    s = verbs.add_parser(
        "serve",
        help="the web app and JSON API over a project",
        description="Serve the browser front end and the JSON API (its page: /docs). On a "
        "loopback address no token is needed; on any other a token is required (made and "
        "printed unless --token is given).",
    )
    s.add_argument("project", type=Path, help="the project folder")
    s.add_argument("--host", default="127.0.0.1", help="the address to bind (default 127.0.0.1)")
    s.add_argument("--port", type=_port, default=8765, help="the port (default 8765)")
    s.add_argument(
        "--token",
        type=_token,
        help=f"the access token to require, at least {MIN_TOKEN_LENGTH} characters "
        "(default: made when not loopback)",
    )
    s.add_argument("--head-model", help="the head model to fit (default: the project's)")
    s.add_argument("--checkpoint", help=_CKPT_HELP)
    _add_database(s, "the project's database, instead of DAD3D_DATABASE_URL or the URL "
                  "project.json keeps (a PostgreSQL project only)")  # fmt: skip
    s.set_defaults(func=run_serve)


def _register_export(verbs: Any) -> None:
    e = verbs.add_parser(
        "export",
        help="write a track's fits as a DAD-3DHeads split",
        description="Each fitted image marked done (--all: every fitted image) becomes a "
        "sample (the photo as PNG, the fitted mesh, the camera's model-view and projection "
        "matrices, the head box, its attributes); the split is swapped in whole once "
        "complete. Check it with dad3d dataset check.",
    )
    e.add_argument("project", type=Path, help="the project folder")
    e.add_argument("--out", type=Path, required=True, help="the dataset ROOT")
    e.add_argument("--split", choices=SPLITS, default="train", help="(default: train)")
    which = e.add_mutually_exclusive_group()
    which.add_argument(
        "--all",
        dest="only_done",
        action="store_false",
        help="every fitted image, those still in progress or needing review included "
        "(default: only images marked done)",
    )
    which.add_argument(
        "--only-done",
        dest="only_done",
        action="store_true",
        help="only images marked done (the default; kept for scripts that say it)",
    )
    e.set_defaults(only_done=True)
    e.add_argument("--track", type=_track, default="main", help=_TRACK_HELP)
    e.add_argument("--overwrite", action="store_true", help="replace the split if it exists")
    e.add_argument("--json", action="store_true", help="print what was written as JSON")
    e.set_defaults(func=run_export)


def _register_quality(verbs: Any) -> None:
    q = verbs.add_parser(
        "quality",
        help="F_Q: the agreement of labellers (one track each) on the same photos",
        description="F_Q = mean over images labelled in >= 2 tracks of the mean pairwise "
        "point distance over sqrt(w h) of the mean labelling's box, per labelling mode "
        "(pins: the fit's 68 landmarks; points68: the placed points). Lower is better. Each "
        "image (by file name) with its F_Q, its labellers, the best sample (undecided when "
        "tied, as two labellers always are) and the labellings that never moved from the "
        "suggestion (F_Q reads those as agreement).",
    )
    q.add_argument("project", type=Path, help="the project folder")
    q.add_argument(
        "--track",
        type=_track,
        action="append",
        help="(repeatable) the tracks to compare (default: every track)",
    )
    q.add_argument("--only-done", action="store_true", help="only annotations marked done")
    q.add_argument("--json", action="store_true", help="the per-image values too, as JSON")
    q.set_defaults(func=run_quality)


def run_init(args: argparse.Namespace) -> int:
    from ..annotate.project import init_project

    def progress(message: str) -> None:
        if args.verbose:
            print(message, file=sys.stderr)

    if args.database is not None:
        require("annotate", "dad3d annotate init --database")
    report = init_project(
        args.project,
        args.images,
        head_model=args.head_model,
        suggest=not args.no_suggest,
        checkpoint=args.checkpoint,
        progress=progress,
        database=args.database,
    )
    line = f"{args.project}: added {len(report.added)} image(s)"
    if report.already_present:
        line += f", {report.already_present} already present"
    if report.suggested:
        line += f"; pre-annotated {report.suggested} ({report.no_face} without a face found)"
    print(line)
    if args.database is not None:
        from ..annotate.database import has_password, redact

        print(f"{args.project}: the store is in {redact(args.database)}")
        if has_password(args.database):
            print(
                f"note: the password given in --database is not kept in "
                f"{args.project}/project.json; give it to serve and the other verbs by "
                "PGPASSWORD, ~/.pgpass, a service file or DAD3D_DATABASE_URL",
                file=sys.stderr,
            )
    return 0


def run_serve(args: argparse.Namespace) -> int:
    require("annotate", "dad3d annotate serve")
    from ..annotate.server import serve

    if not (args.project / "project.json").is_file():
        raise InputError(f"{args.project}: not an annotation project (dad3d annotate init)")
    if args.database is not None:
        import os

        from ..annotate.database import DATABASE_ENV
        from ..annotate.project import Project

        Project.open(args.project, args.database).close()  # a bad URL: one line, now
        os.environ[DATABASE_ENV] = args.database  # what Project.open reads first after it
    serve(
        args.project,
        host=args.host,
        port=args.port,
        token=args.token,
        head_model=args.head_model,
        checkpoint=args.checkpoint,
    )
    return 0


def run_export(args: argparse.Namespace) -> int:
    from ..annotate.export import export_project

    report = export_project(
        args.project,
        args.out,
        split=args.split,
        only_done=args.only_done,
        track=args.track,
        overwrite=args.overwrite,
    )
    if args.json:
        out = {
            "split_file": str(report.split_file),
            "written": report.written,
            "skipped": report.skipped,
        }
        print(json.dumps(out, indent=2))
    else:
        print(
            f"wrote {report.split_file}: {len(report.written)} sample(s); "
            f"{len(report.skipped)} image(s) left out"
        )
    return 0


def _register_team(verbs: Any) -> None:
    u = verbs.add_parser(
        "user",
        help="team accounts: each member's own token names them on every edit",
        description="add NAME prints a new token once (the store keeps only its SHA-256): "
        "the member types it in the page's Token field (or opens the URL with ?token=), "
        "and every edit they make is signed with their name. Roles: annotator (labels the "
        "images assigned to them, or any unassigned one) and reviewer (edits and reviews "
        "every image).",
    )
    u.add_argument(
        "action",
        choices=("add", "list", "remove"),
        help="add NAME (prints the token), list, or remove NAME",
    )
    u.add_argument("project", type=Path, help="the project folder")
    u.add_argument("name", nargs="?", help="the member's name (add, remove)")
    u.add_argument(
        "--role",
        choices=("annotator", "reviewer"),
        default="annotator",
        help="add: annotator (default; labels their images) or reviewer (edits and reviews all)",
    )
    u.set_defaults(func=run_user)
    a = verbs.add_parser(
        "assign",
        help="assign images to a team member (their work queue)",
        description="IMAGES: ids and ranges, such as 1-20,25 (the ids of the page and the "
        "API), or 'all'. An annotator may edit only the images assigned to them and the "
        "unassigned ones; --to none unassigns.",
    )
    a.add_argument("project", type=Path, help="the project folder")
    a.add_argument("--to", required=True, help="the member's name, or none")
    a.add_argument("--images", required=True, help="ids and ranges (1-20,25) or all")
    a.set_defaults(func=run_assign)


def _image_ids(spec: str, known: list[int]) -> list[int]:
    if spec.strip().lower() == "all":
        return known
    out: list[int] = []
    for part in spec.split(","):
        part = part.strip()
        try:
            lo, _, hi = part.partition("-")
            first, last = int(lo), int(hi or lo)
        except ValueError:
            raise InputError(
                f"--images: expected ids and ranges such as 1-20,25, got {part!r}"
            ) from None
        if first > last:
            raise InputError(f"--images: {part!r} is an empty range")
        out += range(first, last + 1)
    missing = sorted(set(out) - set(known))
    if missing:
        raise InputError(
            f"--images: no image {missing[0]} in the project (ids 1 to {max(known, default=0)})"
        )
    return sorted(set(out))


def run_user(args: argparse.Namespace) -> int:
    import hashlib
    import secrets

    from ..annotate.project import Project

    project = Project.open(args.project)
    try:
        if args.action == "list":
            for name, role in project.store.users():
                print(f"{name}\t{role}")
            return 0
        if not args.name or not args.name.strip() or len(args.name) > 100:
            raise UsageError(
                f"annotate user {args.action}: give the member's NAME (1 to 100 characters)"
            )
        name = args.name.strip()
        if args.action == "remove":
            if not project.store.remove_user(name):
                raise InputError(f"{args.project}: no user {name!r}")
            print(f"removed {name} (their edits stay, signed with their name)")
            return 0
        if name.lower() == "anonymous":
            raise InputError("a user cannot be called 'anonymous'")
        token = secrets.token_urlsafe(24)
        project.store.add_user(name, hashlib.sha256(token.encode()).hexdigest(), args.role)
        print(f"added {name} ({args.role}); their token, shown once: {token}")
        return 0
    finally:
        project.close()


def run_assign(args: argparse.Namespace) -> int:
    from ..annotate.project import Project

    project = Project.open(args.project)
    try:
        to = None if args.to.strip().lower() == "none" else args.to.strip()
        if to is not None and to not in {n for n, _ in project.store.users()}:
            raise InputError(f"{args.project}: no user {to!r} (dad3d annotate user add first)")
        ids = _image_ids(args.images, [r.id for r in project.store.images()])
        project.store.assign(ids, to)
        print(f"{len(ids)} image(s) {'assigned to ' + to if to else 'unassigned'}")
        return 0
    finally:
        project.close()


def run_quality(args: argparse.Namespace) -> int:
    from ..annotate.project import Project
    from ..annotate.quality import project_quality

    project = Project.open(args.project)
    reports = project_quality(project, args.track, args.only_done)
    if args.json:
        print(json.dumps({mode: r.to_json() for mode, r in reports.items()}, indent=2))
        return 0
    for mode, r in reports.items():
        value = f"n/a ({r.why_none()})" if r.fq is None else f"{r.fq:.4f}"
        print(f"{mode}: F_Q {value} over {r.num_images} image(s)")
        for name, q in r.images.items():
            best = q.best if q.best is not None else "undecided (a tie)"
            line = f"  {name}: F_Q {q.value:.4f}, {', '.join(q.annotators)}; best {best}"
            if q.unmoved:
                line += f"; never moved from the suggestion: {', '.join(q.unmoved)}"
            print(line)
        if r.num_unmoved:
            print(
                f"  warning: {r.num_unmoved} labelling(s) never moved from the suggestion: "
                "F_Q reads them as agreement, not as checked labels"
            )
    return 0
