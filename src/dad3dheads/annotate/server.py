"""The annotation server: the JSON API of ``docs/annotate.md`` and the browser front end.

:func:`create_app` builds the FastAPI app over one project
(:class:`~dad3dheads.annotate.service.AnnotationService` does the work);
:func:`serve` runs it with uvicorn. Errors: an unknown image is 404, a stale
``base_version`` (or nothing to undo / redo) 409 with the current ``version`` in
the body, bad input 422 with the message, an oversized upload 413, a missing or
wrong token 401. Images are served by id only: no route takes a path.

Access: bound to a loopback address the server answers this machine only and
needs no token (requests naming another ``Host`` are refused, against DNS
rebinding); bound to any other address a token is required on every ``/api``
route, as the header ``X-Dad3d-Token`` (or ``?token=`` where a header cannot be
set, e.g. an ``<img>``'s URL). A state-changing request whose ``Origin`` is
another site is refused (403) either way.
"""

from __future__ import annotations

import errno
import hashlib
import ipaddress
import logging
import secrets
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

import orjson

from ..extras import require

require("annotate", "dad3dheads.annotate.server")

from fastapi import APIRouter, Depends, FastAPI, Header, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Receive, Scope, Send

from ..errors import InputError
from .project import MAX_IMAGE_BYTES, Project
from .service import AnnotationService
from .store import ConflictError, NotFoundError
from .uploads import TooLargeError, read_upload

log = logging.getLogger(__name__)

__all__ = ["LOOPBACK_HOSTS", "STATIC_DIR", "TOKEN_HEADER", "create_app", "is_loopback", "serve"]

TOKEN_HEADER = "X-Dad3d-Token"
STATIC_DIR = Path(__file__).parent / "static"
LOOPBACK_HOSTS = ["localhost", "127.0.0.1", "::1", "[::1]"]
_TRACK = r"^[A-Za-z0-9_.\-]{1,64}$"

Track = Annotated[str, Query(pattern=_TRACK, description="the annotation's track")]


def _annotator(
    request: Request,
    header: Annotated[
        str | None,
        Header(
            alias="X-Annotator",
            max_length=100,
            description="who makes this edit (required on every edit: 422 without one, or "
            "with 'anonymous'); recorded with it. A team member's own token names them "
            "instead (``dad3d annotate user add``)",
        ),
    ] = None,
) -> str | None:
    user = getattr(request.state, "user", None)
    return user[0] if user is not None else header


Annotator = Annotated[str | None, Depends(_annotator)]
#: the mesh as bytes: ``?format=binary`` or this ``Accept`` type
BINARY = "application/octet-stream"


class _Edit(BaseModel):
    base_version: int = Field(ge=0, description="the version this edit was made on")
    client_id: str | None = Field(
        default=None,
        max_length=100,
        description="a unique id of this edit, chosen by the client: a retried request "
        "with the same id is applied once (the answer says replayed: true)",
    )


class PinsBody(_Edit):
    pins: list[Any] = Field(
        description='pins: {"vertex": i, "x": px, "y": px} or {"face": f, "bary": [a, b, c], '
        '"x": px, "y": px}, optional "weight" (image pixels, origin top-left)'
    )


class PointsBody(_Edit):
    points: list[Any] = Field(description="68 points, each [x, y] or null (not placed)")


class StatusBody(_Edit):
    status: Literal["todo", "in_progress", "done", "needs_review"]


class AttributesBody(_Edit):
    attributes: dict[str, Any] = Field(
        description="the dataset's attributes (quality, gender, expression, age, occlusions, "
        "pose, standard light); replaces the image's attributes"
    )


class VersionBody(_Edit):
    pass


class SuggestBody(BaseModel):
    box: list[float] | None = Field(
        default=None,
        min_length=4,
        max_length=4,
        description="the face box [x, y, w, h] (pixels) to pre-annotate; default the "
        "detector's best face",
    )


class ReviewBody(_Edit):
    verdict: Literal["accept", "reject"]
    comment: str = Field(default="", max_length=2000, description="what to fix (a reject's)")


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _json(obj: Any, status: int = 200) -> Response:
    return Response(orjson.dumps(obj), status_code=status, media_type="application/json")


class _OriginGuard:
    """Refuse a state-changing request sent by another site's page (CSRF): its ``Origin``
    must name the host the request was sent to."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] not in ("GET", "HEAD", "OPTIONS"):
            headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope["headers"]}
            origin, host = headers.get("origin"), headers.get("host", "")
            if origin is not None and origin.split("://", 1)[-1] != host:
                await _json({"detail": "cross-site request refused"}, 403)(scope, receive, send)
                return
        await self.app(scope, receive, send)


#: the largest request body of a JSON route (1,000 pins are about 60 kB); uploads have
#: their own limit, the photo's
MAX_JSON_BODY = 1_000_000


class _BodyLimit:
    """A request body larger than its route allows is a 413 before it is read whole."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        upload = scope["method"] == "POST" and scope["path"].rstrip("/") == "/api/images"
        limit = MAX_IMAGE_BYTES + 65536 if upload else MAX_JSON_BODY
        headers = dict(scope["headers"])
        try:
            declared = int(headers.get(b"content-length", b"0"))
        except ValueError:
            declared = 0
        too_big = _json({"detail": f"the request body is larger than {limit:,} bytes"}, 413)
        if declared > limit:
            await too_big(scope, receive, send)
            return
        seen = 0

        async def counted() -> Any:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > limit:
                raise TooLargeError(f"the request body is larger than {limit:,} bytes")
            return message

        await self.app(scope, counted, send)


def create_app(
    project: str | Path | Project,
    head_model: str | None = None,
    token: str | None = None,
    checkpoint: str | Path | None = None,
    allowed_hosts: list[str] | None = None,
) -> FastAPI:
    """The app over ``project`` (a path or an opened project).

    Args:
        head_model: the head model to fit (default the project's).
        token: when given, every ``/api`` route needs it (module docstring).
        checkpoint: the network for ``POST /api/images/{id}/suggest``.
        allowed_hosts: the ``Host`` names accepted (default any; :func:`serve` passes the
            loopback names when bound to loopback).
    """
    if token is not None and not token.strip():
        raise InputError("an empty token would let every request in: give a token or None")
    proj = project if isinstance(project, Project) else Project.open(project)
    service = AnnotationService(proj, head_model=head_model, checkpoint=checkpoint)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        proj.store.close()  # every thread's connection, when the server stops

    app = FastAPI(
        title="dad3d annotate",
        description="Pin-based head-model annotation (docs/annotate.md).",
        version=service.info()["version"],
        lifespan=lifespan,
    )
    app.state.service = service
    app.state.token_required = token is not None
    _add_error_handlers(app)
    app.include_router(_api(service, token))
    _add_front_end(app)
    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)
    app.add_middleware(_OriginGuard)
    app.add_middleware(_BodyLimit)
    return app


def _add_error_handlers(app: FastAPI) -> None:
    async def not_found(request: Request, exc: Exception) -> Response:
        return _json({"detail": str(exc)}, 404)

    async def conflict(request: Request, exc: Exception) -> Response:
        assert isinstance(exc, ConflictError)
        return _json({"detail": str(exc), "version": exc.version}, 409)

    async def bad_input(request: Request, exc: Exception) -> Response:
        code = 413 if isinstance(exc, TooLargeError) else 422
        return _json({"detail": " ".join(str(exc).split())}, code)

    async def invalid(request: Request, exc: Exception) -> Response:
        # what was wrong and where, never the body itself (it may be megabytes)
        assert isinstance(exc, RequestValidationError)
        errors = [
            {"loc": list(e.get("loc", ()))[:6], "msg": str(e.get("msg", ""))[:200]}
            for e in exc.errors()[:20]
        ]
        return _json({"detail": errors}, 422)

    app.add_exception_handler(NotFoundError, not_found)
    app.add_exception_handler(ConflictError, conflict)
    app.add_exception_handler(InputError, bad_input)
    app.add_exception_handler(RequestValidationError, invalid)

    async def system(request: Request, exc: Exception) -> Response:
        # a full disk, a permission lost: JSON that says what, the path only in the log
        assert isinstance(exc, OSError)
        log.error("%s %s: %s", request.method, request.url.path, exc)
        full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
        what = "the server's disk is full" if full else "the server could not read or write"
        return _json(
            {"detail": f"{what} ({exc.strerror or type(exc).__name__})"}, 507 if full else 500
        )

    app.add_exception_handler(OSError, system)


def _token_check(token: str | None, s: AnnotationService) -> Any:
    """The server's token, or a team member's own (``dad3d annotate user add``: it names
    them, ``request.state.user = (name, role)``); none needed on a loopback server
    without users' tokens given."""

    def check(request: Request) -> None:
        request.state.user = None
        given = request.headers.get(TOKEN_HEADER) or request.query_params.get("token") or ""
        if token is not None and secrets.compare_digest(given.encode(), token.encode()):
            return
        if given:
            user = s.store.user_by_token(hashlib.sha256(given.encode()).hexdigest())
            if user is not None:
                request.state.user = user
                return
        if token is not None or given:
            raise HTTPException(401, f"a valid {TOKEN_HEADER} header is required")

    return check


def _may_edit(s: AnnotationService) -> Any:
    """A team annotator edits the images assigned to them (or unassigned ones); a reviewer
    any; a review needs a reviewer. Without accounts everyone may (the server's token)."""

    def check(request: Request, image_id: int) -> None:
        user = getattr(request.state, "user", None)
        if user is None or user[1] == "reviewer":
            return
        if request.url.path.endswith("/review"):
            raise HTTPException(403, f"{user[0]} is an annotator: a review needs a reviewer")
        owner = s.store.assignee(image_id)  # one row, not the whole table, per edit
        if owner is not None and owner != user[0]:
            raise HTTPException(403, f"image {image_id} is assigned to {owner}")

    return check


def _api(s: AnnotationService, token: str | None) -> APIRouter:
    r = APIRouter(prefix="/api", dependencies=[Depends(_token_check(token, s))])
    _read_routes(r, s)
    _edit_routes(r, s)
    return r


def _read_routes(r: APIRouter, s: AnnotationService) -> None:
    @r.get("/info", summary="head model, vertex and face counts, tool version, track, annotator")
    def info(request: Request, track: Track = "main", annotator: Annotator = None) -> Response:
        out = s.info(track, annotator)
        user = getattr(request.state, "user", None)
        member = None if user is None else {"name": user[0], "role": user[1]}
        return _json({**out, "token_required": request.app.state.token_required, "user": member})

    @r.get("/topology", summary="faces, the 68-landmark embedding, the 191 keypoints")
    def topology() -> Response:
        return _json(s.head.topology)

    @r.get("/images", summary="every image with its status and version in the track")
    def images(track: Track = "main") -> Response:
        return _json(s.list_images(track))

    @r.get("/images/{image_id}", summary="the annotation object")
    def annotation(image_id: int, track: Track = "main") -> Response:
        return _json(s.annotation(image_id, track))

    @r.get("/images/{image_id}/file", summary="the image's bytes")
    def image_file(image_id: int) -> Response:
        path, media = s.image_file(image_id)
        return FileResponse(path, media_type=media, headers={"Cache-Control": "max-age=86400"})

    @r.get("/images/{image_id}/thumb", summary="a small JPEG of the image (the work queue's)")
    def thumb(image_id: int) -> Response:
        data = s.thumbnail(image_id)
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "max-age=3600"})

    @r.get("/images/{image_id}/mesh", summary="the fitted mesh: pixels, camera frame, visibility")
    def mesh(
        request: Request,
        image_id: int,
        track: Track = "main",
        format: Annotated[
            Literal["json", "binary"] | None,
            Query(description="binary: little-endian float32 bytes (X-Mesh-Layout)"),
        ] = None,
    ) -> Response:
        binary = format == "binary" or (
            format is None and BINARY in request.headers.get("accept", "")
        )
        if not binary:
            return Response(
                orjson.dumps(s.mesh(image_id, track)),
                media_type="application/json",
                headers={"Vary": "Accept"},
            )
        body, headers = s.mesh_binary(image_id, track)
        return Response(body, media_type=BINARY, headers={**headers, "Vary": "Accept"})

    @r.get("/images/{image_id}/quality", summary="the image's F_Q over its tracks, per mode")
    def quality(
        image_id: int,
        tracks: Annotated[
            list[str] | None,
            Query(alias="track", description="(repeatable) the tracks to compare; default all"),
        ] = None,
    ) -> Response:
        return _json(s.quality(image_id, tracks))

    @r.get("/images/{image_id}/history", summary="the edits, oldest first")
    def history(image_id: int, track: Track = "main", states: bool = False) -> Response:
        return _json(s.history(image_id, track, states))


def _edit_routes(r: APIRouter, s: AnnotationService) -> None:
    may_edit = [Depends(_may_edit(s))]

    @r.post("/images", summary="add a photo (multipart form or raw body)", status_code=201)
    async def upload(
        request: Request,
        name: Annotated[str | None, Query(max_length=255)] = None,
        suggest: bool = False,
    ) -> Response:
        limit = MAX_IMAGE_BYTES + 65536  # the photo and a multipart form's framing
        if int(request.headers.get("content-length") or 0) > limit:
            raise TooLargeError(f"the upload is larger than {MAX_IMAGE_BYTES:,} bytes")
        content_type = request.headers.get("content-type", "")
        data, filename = await read_upload(request.stream(), content_type, name, limit)
        out = await run_in_threadpool(s.add_image, data, filename, suggest)
        return _json(out, 201 if out["added"] else 200)

    @r.put("/images/{image_id}/pins", summary="replace the pins and re-fit", dependencies=may_edit)
    def pins(
        image_id: int, body: PinsBody, annotator: Annotator = None, track: Track = "main"
    ) -> Response:
        args = (body.pins, body.base_version, annotator, body.client_id)
        return _json(s.put_pins(image_id, track, *args))

    @r.put(
        "/images/{image_id}/points",
        summary="the plain 68-point labelling mode",
        dependencies=may_edit,
    )
    def points(
        image_id: int, body: PointsBody, annotator: Annotator = None, track: Track = "main"
    ) -> Response:
        args = (body.points, body.base_version, annotator, body.client_id)
        return _json(s.put_points(image_id, track, *args))

    @r.put("/images/{image_id}/status", summary="set the review status", dependencies=may_edit)
    def status(
        image_id: int, body: StatusBody, annotator: Annotator = None, track: Track = "main"
    ) -> Response:
        args = (body.status, body.base_version, annotator, body.client_id)
        return _json(s.put_status(image_id, track, *args))

    @r.put(
        "/images/{image_id}/attributes", summary="set the dataset attributes", dependencies=may_edit
    )
    def attributes(
        image_id: int,
        body: AttributesBody,
        annotator: Annotator = None,
        track: Track = "main",
    ) -> Response:
        args = (body.attributes, body.base_version, annotator, body.client_id)
        return _json(s.put_attributes(image_id, track, *args))

    @r.put(
        "/images/{image_id}/review",
        summary="a reviewer's accept / reject, with a comment",
        dependencies=may_edit,
    )
    def review(
        image_id: int, body: ReviewBody, annotator: Annotator = None, track: Track = "main"
    ) -> Response:
        args = (body.verdict, body.comment, body.base_version, annotator, body.client_id)
        return _json(s.put_review(image_id, track, *args))

    @r.post(
        "/images/{image_id}/undo",
        summary="undo the last edit (409: nothing to undo)",
        dependencies=may_edit,
    )
    def undo(
        image_id: int, body: VersionBody, annotator: Annotator = None, track: Track = "main"
    ) -> Response:
        args = (body.base_version, annotator, body.client_id)
        return _json(s.travel("undo", image_id, track, *args))

    @r.post(
        "/images/{image_id}/redo",
        summary="redo the edit last undone (409: none)",
        dependencies=may_edit,
    )
    def redo(
        image_id: int, body: VersionBody, annotator: Annotator = None, track: Track = "main"
    ) -> Response:
        args = (body.base_version, annotator, body.client_id)
        return _json(s.travel("redo", image_id, track, *args))

    @r.post("/images/{image_id}/suggest", summary="run the network on the image (pre-annotation)")
    def suggest(image_id: int, body: SuggestBody | None = None, track: Track = "main") -> Response:
        return _json(s.suggest(image_id, track, None if body is None else body.box))


def _add_front_end(app: FastAPI) -> None:
    """``/`` the front end's ``index.html``, its other files at ``/static/...`` and at the
    root (whichever way the page refers to them); a short page when it is not installed."""

    @app.get("/", include_in_schema=False)
    def index() -> Response:
        page = STATIC_DIR / "index.html"
        if page.is_file():
            return FileResponse(page, media_type="text/html")
        return HTMLResponse(
            "<!doctype html><title>dad3d annotate</title><p>The front end is not installed "
            "(no annotate/static/index.html). The API is at <a href='/docs'>/docs</a>.</p>"
        )

    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
        app.mount("/", StaticFiles(directory=STATIC_DIR), name="front-end")


def serve(
    project: str | Path,
    host: str = "127.0.0.1",
    port: int = 8765,
    token: str | None = None,
    head_model: str | None = None,
    checkpoint: str | Path | None = None,
) -> None:
    """Run the server until interrupted. Bound to a non-loopback ``host`` without a
    ``token``, one is made (``secrets.token_urlsafe``) and printed with the URL."""
    import uvicorn

    loopback = is_loopback(host)
    if token is None and not loopback:
        token = secrets.token_urlsafe(24)
    app = create_app(
        project,
        head_model=head_model,
        token=token,
        checkpoint=checkpoint,
        # on loopback: the loopback names, and the address bound (127.0.0.2 is loopback too)
        allowed_hosts=sorted({*LOOPBACK_HOSTS, host, f"[{host}]"}) if loopback else None,
    )
    shown = host
    if host in ("0.0.0.0", "::"):  # every interface: a URL needs one of this machine's names
        shown = socket.gethostname() or "localhost"
    shown = f"[{shown}]" if ":" in shown else shown
    url = f"http://{shown}:{port}/"
    sock = _listen(host, port)  # bound before anything is printed: a busy port says so
    if token is not None:
        print(f"token: {token}  (send it as the {TOKEN_HEADER} header)", flush=True)
        url += f"?token={token}"
    print(f"dad3d annotate: serving {Path(project)} at {url}", flush=True)
    try:
        uvicorn.run(app, host=host, port=port, fd=sock.fileno(), log_level="warning")
    finally:
        sock.close()


def _listen(host: str, port: int) -> socket.socket:
    """A socket bound to ``host:port``; an address in use or not this machine's is an
    ``InputError`` saying so (exit 1), not a server that exits later with its own code."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InputError(
            f"--host {host}: not an address of this machine ({exc.strerror})"
        ) from None
    family, kind, proto, _, address = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        raise InputError(f"{host}:{port}: cannot listen there ({exc.strerror})") from None
    sock.set_inheritable(True)
    return sock
