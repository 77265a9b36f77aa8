"""What the annotation server does, without HTTP: one method per route of
``docs/annotate.md``, each returning plain JSON-ready data.

Every edit is validated (bad pins, points, statuses or attributes raise
:class:`~dad3dheads.errors.InputError`, answered 422), fitted when it changes
the targets (warm started from the current fit, pulled toward the image's
prior: its suggestion's fit, or the frontal start pose), and stored in one
transaction against the version it was made on
(:meth:`~dad3dheads.annotate.store.Store.edit`: a stale version raises
:class:`~dad3dheads.annotate.store.ConflictError`, answered 409). The fit happens
before the transaction, so a slow fit never holds the store's write lock; the
version is checked again inside it.

Every edit names its annotator (:func:`check_annotator`: not empty, not
``anonymous``). An edit of the pins, points or attributes of a ``done`` annotation
reopens it (status back to ``in_progress``; the answer says ``reopened: true``):
what was checked is no longer what is there.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .. import __version__
from ..errors import InputError
from ..fitting import pins_to_json
from ..fitting.pins import Pin
from .head import MESH_LAYOUT, mesh_bytes, mesh_json, on_the_prior, shared_head
from .project import IMAGES_DIR, Project, stage_image
from .store import STATUSES, ConflictError, Head, ImageRow, NotFoundError
from .suggest import Suggester

log = logging.getLogger(__name__)

__all__ = ["ANNOTATOR_HEADER", "MEDIA_TYPES", "AnnotationService", "check_annotator"]

#: the header (HTTP) an edit names its annotator in
ANNOTATOR_HEADER = "X-Annotator"
#: the edits that change what a ``done`` annotation was checked for: they reopen it
REOPENING_EDITS = ("pins", "points", "attributes")


def check_annotator(name: str | None) -> str:
    """The annotator's name, stripped; an :class:`InputError` (422) for none, a blank
    one or ``anonymous`` (what a client sent when nobody was named)."""
    clean = (name or "").strip()
    if not clean or clean.lower() == "anonymous":
        got = "none" if name is None else repr(name)
        raise InputError(
            f"{ANNOTATOR_HEADER}: an edit must name its annotator (1 to 100 characters, "
            f"not 'anonymous'), got {got}"
        )
    if len(clean) > 100 or not clean.isprintable():
        raise InputError(
            f"{ANNOTATOR_HEADER}: an annotator's name is 1 to 100 printable characters, "
            f"got {len(clean)} characters"
        )
    return clean


MEDIA_TYPES = {
    ".jpg": "image/jpeg",
    ".png": "image/png",
    ".bmp": "image/bmp",
    ".webp": "image/webp",
    ".tif": "image/tiff",
}
_MESH_CACHE = 32
_F = TypeVar("_F", bound=Callable[..., Any])


def _serialised(method: _F) -> _F:
    """Run an edit of ``(image_id, track)`` under that annotation's lock: within this
    process the version check, the fit and the commit of one annotation follow each other
    (a second client's stale edit is refused before it fits, not after); across processes
    the store's transaction still checks the version."""

    @functools.wraps(method)
    def run(self: AnnotationService, image_id: int, track: str, *args: Any, **kw: Any) -> Any:
        with self._lock_of(image_id, track):
            return method(self, image_id, track, *args, **kw)

    return run  # type: ignore[return-value]


#: the weight of each suggested landmark the annotator has not pinned, in a pin fit of a
#: pre-annotated image (a pin weighs 1): the pre-annotation anchors what no pin moved, so
#: that moving one point moves that point (its lip, its brow), not the whole head; with a
#: dozen pins the pins decide (12 against 56 x 0.1)
ANCHOR_WEIGHT = 0.1


def _mesh_point(p: Pin) -> tuple[Any, ...]:
    """The mesh point a pin holds (its vertex, or its face and weights)."""
    bary = None if p.bary is None else tuple(round(float(b), 4) for b in p.bary)
    return (p.vertex, p.face, bary)


def anchors(suggested: list[Pin], pins: list[Pin]) -> list[Pin]:
    """The suggested pins (on the prior fit's pixels) whose mesh point no pin of the
    annotator holds, at :data:`ANCHOR_WEIGHT`."""
    taken = {_mesh_point(p) for p in pins}
    return [
        dataclasses.replace(p, weight=ANCHOR_WEIGHT)
        for p in suggested
        if _mesh_point(p) not in taken
    ]


#: the work queue's thumbnails: longer side (pixels), and how many the server keeps
#: (about 4 KB each)
THUMB_SIZE = 96
MAX_THUMBS = 5000

#: a reviewer's verdicts (``put_review``): accept marks the labelling done, reject sends
#: it back to its labeller with a comment
REVIEW_VERDICTS = ("accept", "reject")
MAX_COMMENT = 2000


class AnnotationService:
    """One project's annotation operations (module docstring).

    Args:
        project: the opened project.
        head_model: the head model to fit (default the project's); it must have the
            project's vertex count.
        checkpoint: the network for pre-annotation (default the shipped model).
    """

    def __init__(
        self,
        project: Project,
        head_model: str | None = None,
        checkpoint: str | Path | None = None,
    ) -> None:
        self.project = project
        self.store = project.store
        self.head = shared_head(head_model or project.head_model)
        want = project.meta.get("num_vertices")
        if want is not None and int(want) != self.head.num_vertices:
            raise InputError(
                f"head model {self.head.spec!r} has {self.head.num_vertices} vertices; the "
                f"project {project.root} was made with {want} ({project.head_model!r})"
            )
        self.suggester = Suggester(self.head, checkpoint)
        self._thumbs: OrderedDict[tuple[int, int], bytes] = OrderedDict()
        self._thumb_lock = threading.Lock()
        self._meshes: OrderedDict[tuple[Any, ...], dict[str, Any]] = OrderedDict()
        self._mesh_lock = threading.Lock()
        self._edit_locks: dict[tuple[int, str], threading.Lock] = {}
        self._edit_locks_guard = threading.Lock()

    def _lock_of(self, image_id: int, track: str) -> threading.Lock:
        with self._edit_locks_guard:
            return self._edit_locks.setdefault((image_id, track), threading.Lock())

    # ------------------------------------------------------------------ reads
    def info(self, track: str = "main", annotator: str | None = None) -> dict[str, Any]:
        """The project's facts, and the ``track`` and ``annotator`` (``None`` when none
        was named) this request was made as, for the page to show."""
        return {
            "project": self.project.name,
            "track": track,
            "annotator": (annotator or "").strip() or None,
            "head_model": self.head.spec,
            "head_model_name": self.head.data.name,
            "num_vertices": self.head.num_vertices,
            "num_faces": self.head.num_faces,
            "num_images": len(self.store.images()),
            "tracks": self.store.tracks(),
            "statuses": list(STATUSES),
            "version": __version__,
        }

    def list_images(self, track: str) -> list[dict[str, Any]]:
        heads = self.store.heads(track)
        assigned = self.store.assignments()
        out = []
        for row in self.store.images():
            version, state = heads.get(row.id, (0, {"status": "todo"}))
            out.append(
                {
                    "id": row.id,
                    "file": row.file,
                    "original_name": row.original_name,
                    "width": row.width,
                    "height": row.height,
                    "status": state["status"],
                    "version": version,
                    "assigned_to": assigned.get(row.id),
                }
            )
        return out

    def annotation(self, image_id: int, track: str) -> dict[str, Any]:
        return self._object(self.store.image(image_id), self.store.head(image_id, track))

    def _object(self, row: ImageRow, h: Head) -> dict[str, Any]:
        s = h.state
        suggestion = self.store.suggestion(row.id)
        if suggestion is not None:
            suggestion = on_the_prior(suggestion)
            suggestion["pin_names"] = self.head.names.of_pins(suggestion.get("pins") or [])
        out = {
            "id": row.id,
            "file": row.file,
            "original_name": row.original_name,
            "width": row.width,
            "height": row.height,
            "version": h.version,
            "status": s["status"],
            "track": h.track,
            "mode": s["mode"],
            "pins": s["pins"],
            "pin_names": self.head.names.of_pins(s["pins"] or []),
            "points_68": s["points_68"],
            "attributes": s["attributes"],
            "suggestions": [] if suggestion is None else [suggestion],
            "fit": s["fit"],
            "review": s.get("review"),
            "can_undo": h.undo_to is not None,
            "can_redo": h.redo_to is not None,
        }
        if h.replayed:
            out["replayed"] = True
        return out

    def image_file(self, image_id: int) -> tuple[Path, str]:
        """The image's copy in the project and its media type; a copy deleted from the
        project is a 404 whose message does not name the server's folders (the log does)."""
        row = self.store.image(image_id)
        path = self.project.image_path(row)
        if not path.is_file():
            log.error("image %d: its copy %s is missing from the project", image_id, path)
            raise NotFoundError(f"image {image_id}: its file is missing from the project")
        return path, MEDIA_TYPES.get(Path(row.file).suffix, "image")

    def thumbnail(self, image_id: int, size: int = THUMB_SIZE) -> bytes:
        """A JPEG of the image, its longer side ``size`` pixels at most (EXIF orientation
        applied, as the page shows the photo), kept in memory for the server's life."""
        key = (image_id, size)
        with self._thumb_lock:
            if key in self._thumbs:
                self._thumbs.move_to_end(key)
                return self._thumbs[key]
        import io

        from PIL import Image, ImageOps

        path, _ = self.image_file(image_id)
        with Image.open(path) as opened:
            small = ImageOps.exif_transpose(opened).convert("RGB")
            small.thumbnail((size, size), Image.Resampling.LANCZOS)
            buf = io.BytesIO()
            small.save(buf, "JPEG", quality=80)
        data = buf.getvalue()
        with self._thumb_lock:
            self._thumbs[key] = data
            while len(self._thumbs) > MAX_THUMBS:
                self._thumbs.popitem(last=False)
        return data

    def quality(self, image_id: int, tracks: list[str] | None) -> dict[str, Any]:
        """The image's agreement over ``tracks`` (default every track), per mode
        (:func:`~.quality.image_quality`)."""
        from .quality import image_quality

        return image_quality(self.project, image_id, tracks)

    def history(self, image_id: int, track: str, states: bool = False) -> list[dict[str, Any]]:
        return self.store.history(image_id, track, with_states=states)

    def mesh(self, image_id: int, track: str) -> dict[str, Any]:
        """The current fit's mesh (or, before the first fit, the prior's) as JSON."""
        out = self.mesh_arrays(image_id, track)
        return {k: out[k] for k in ("id", "track", "version", "source")} | mesh_json(out)

    def mesh_binary(self, image_id: int, track: str) -> tuple[bytes, dict[str, str]]:
        """The mesh as :data:`~.head.MESH_LAYOUT` bytes and the headers that describe it."""
        out = self.mesh_arrays(image_id, track)
        n = len(out["visible"])
        headers = {
            "X-Mesh-Layout": MESH_LAYOUT,
            "X-Mesh-Vertices": str(n),
            "X-Mesh-Version": str(out["version"]),
            "X-Mesh-Source": str(out["source"]),
            "X-Mesh-Track": str(out["track"]),
        }
        return mesh_bytes(out), headers

    def mesh_arrays(self, image_id: int, track: str) -> dict[str, Any]:
        """The current fit's mesh (or, before the first fit, the prior's) as arrays
        (:meth:`~.head.HeadContext.mesh_arrays`) with ``id``, ``track``, ``version``,
        ``source``; cached by version."""
        row = self.store.image(image_id)
        h = self.store.head(image_id, track)
        key = (image_id, track, h.version)
        with self._mesh_lock:
            if key in self._meshes:
                self._meshes.move_to_end(key)
                return self._meshes[key]
        if h.state["fit"] is not None:
            fit = self.head.head_fit(h.state["fit"], row.width, row.height, "the stored fit")
            source = "fit"
        else:
            fit = self.head.prior(self.store.suggestion(image_id), row.width, row.height)
            source = "prior"
        out: dict[str, Any] = {
            "id": image_id,
            "track": track,
            "version": h.version,
            "source": source,
        }
        out.update(self.head.mesh_arrays(fit))
        with self._mesh_lock:
            self._meshes[key] = out
            while len(self._meshes) > _MESH_CACHE:
                self._meshes.popitem(last=False)
        return out

    # ------------------------------------------------------------------ edits
    def _current(self, image_id: int, track: str, base_version: int) -> tuple[ImageRow, Head]:
        """The image and head, refusing a stale version before any fitting work."""
        row = self.store.image(image_id)
        h = self.store.head(image_id, track)
        if h.version != base_version:
            raise ConflictError(
                f"image {image_id} track {track!r} is at version {h.version}, not "
                f"{base_version}: reload it and edit again",
                h.version,
            )
        return row, h

    def _commit(
        self,
        row: ImageRow,
        h: Head,
        kind: str,
        payload: dict[str, Any],
        state: dict[str, Any],
        annotator: str | None,
        client_id: str | None,
    ) -> dict[str, Any]:
        annotator = check_annotator(annotator)
        if kind in ("pins", "points") and state["status"] == "todo":
            state = {**state, "status": "in_progress"}
        reopened = kind in REOPENING_EDITS and state["status"] == "done"
        if reopened:
            state = {**state, "status": "in_progress"}
        new = self.store.edit(
            row.id, h.track, h.version, kind, payload, state, annotator, client_id
        )
        out = self._object(row, new)
        if reopened:
            out["reopened"] = True
        return out

    def _replayed(self, image_id: int, track: str, client_id: str | None) -> dict[str, Any] | None:
        """The current annotation, marked replayed, when the edit ``client_id`` names is
        stored already (a client retrying a request whose answer it lost)."""
        if client_id is None or not self.store.applied(image_id, track, client_id):
            return None
        h = self.store.head(image_id, track)
        replay = Head(h.image_id, track, h.version, h.state, h.undo_to, h.redo_to, True)
        return self._object(self.store.image(image_id), replay)

    def _refit(self, row: ImageRow, h: Head, **targets: Any) -> dict[str, Any]:
        """Fit the image to ``targets`` (``pins`` or ``landmarks`` + ``visibility``), warm
        started from the annotation's current fit, about the image's prior; the fit
        object the API returns."""
        suggestion = self.store.suggestion(row.id)
        prior = self.head.prior(suggestion, row.width, row.height)
        old = h.state["fit"]
        init = None if old is None else self.head.head_fit(old, row.width, row.height, "fit")
        pins = targets.get("pins")
        if pins and suggestion:
            suggested = self.head.pins(on_the_prior(suggestion).get("pins") or [])
            targets = {**targets, "pins": [*pins, *anchors(suggested, pins)]}
        result = self.head.fitter.fit(row.width, row.height, init=init, prior=prior, **targets)
        if pins:  # the anchors' residuals are not the annotator's: theirs only
            n = len(pins)
            user = result.residuals_px[:n]
            rms = float(np.sqrt(np.mean(user**2)))
            result = dataclasses.replace(
                result, residuals_px=user, points_px=result.points_px[:n], rms_px=rms
            )
        return self.head.fit_object(result.fit, result)

    @_serialised
    def put_pins(
        self,
        image_id: int,
        track: str,
        pins: Any,
        base_version: int,
        annotator: str | None,
        client_id: str | None = None,
    ) -> dict[str, Any]:
        """Replace the pins and re-fit (no pin: no fit)."""
        check_annotator(annotator)
        done = self._replayed(image_id, track, client_id)
        if done is not None:
            return done
        row, h = self._current(image_id, track, base_version)
        parsed = self.head.pins(pins)
        fit = self._refit(row, h, pins=parsed) if parsed else None
        payload = {"pins": pins_to_json(parsed)}
        state = {**h.state, "mode": "pins", "pins": payload["pins"], "fit": fit}
        return self._commit(row, h, "pins", payload, state, annotator, client_id)

    @_serialised
    def put_points(
        self,
        image_id: int,
        track: str,
        points: Any,
        base_version: int,
        annotator: str | None,
        client_id: str | None = None,
    ) -> dict[str, Any]:
        """Replace the 68 placed points (``None`` for one not placed) and fit to them."""
        check_annotator(annotator)
        done = self._replayed(image_id, track, client_id)
        if done is not None:
            return done
        row, h = self._current(image_id, track, base_version)
        clean = _points_68(points)
        shown = np.array([p is not None for p in clean], np.float64)
        fit = None
        if shown.any():
            lm = np.array([p if p is not None else (0.0, 0.0) for p in clean], np.float64)
            fit = self._refit(row, h, landmarks=lm, visibility=shown)
        payload = {"points": clean}
        state = {**h.state, "mode": "points68", "points_68": clean, "fit": fit}
        return self._commit(row, h, "points", payload, state, annotator, client_id)

    @_serialised
    def put_status(
        self,
        image_id: int,
        track: str,
        status: str,
        base_version: int,
        annotator: str | None,
        client_id: str | None = None,
    ) -> dict[str, Any]:
        check_annotator(annotator)
        done = self._replayed(image_id, track, client_id)
        if done is not None:
            return done
        if status not in STATUSES:
            raise InputError(f"status must be one of {list(STATUSES)}, got {status!r}")
        row, h = self._current(image_id, track, base_version)
        state = {**h.state, "status": status}
        return self._commit(row, h, "status", {"status": status}, state, annotator, client_id)

    @_serialised
    def put_attributes(
        self,
        image_id: int,
        track: str,
        attributes: Any,
        base_version: int,
        annotator: str | None,
        client_id: str | None = None,
    ) -> dict[str, Any]:
        """Replace the attributes (the dataset's keys and values only)."""
        from ..data.format import normalise_attributes

        check_annotator(annotator)
        done = self._replayed(image_id, track, client_id)
        if done is not None:
            return done
        clean, problems = normalise_attributes(attributes, "attributes")
        if problems:
            raise InputError(f"attributes: {problems[0]}")
        row, h = self._current(image_id, track, base_version)
        state = {**h.state, "attributes": clean}
        payload = {"attributes": clean}
        return self._commit(row, h, "attributes", payload, state, annotator, client_id)

    @_serialised
    def put_review(
        self,
        image_id: int,
        track: str,
        verdict: str,
        comment: str,
        base_version: int,
        annotator: str | None,
        client_id: str | None = None,
    ) -> dict[str, Any]:
        """A reviewer's verdict on the track's labelling: ``accept`` marks it done,
        ``reject`` sends it back (``in_progress``) with the comment saying what to fix.
        Kept in the state as ``review`` ``{verdict, comment, by, version}`` (the version
        reviewed) and in the history as an edit of kind ``review``."""
        reviewer = check_annotator(annotator)
        done = self._replayed(image_id, track, client_id)
        if done is not None:
            return done
        if verdict not in REVIEW_VERDICTS:
            raise InputError(f"verdict must be one of {list(REVIEW_VERDICTS)}, got {verdict!r}")
        comment = str(comment or "").strip()
        if len(comment) > MAX_COMMENT:
            raise InputError(f"comment: at most {MAX_COMMENT} characters, got {len(comment)}")
        if verdict == "reject" and not comment:
            raise InputError("comment: a rejection must say what to fix")
        row, h = self._current(image_id, track, base_version)
        review = {"verdict": verdict, "comment": comment, "by": reviewer, "version": h.version}
        status = "done" if verdict == "accept" else "in_progress"
        state = {**h.state, "status": status, "review": review}
        return self._commit(row, h, "review", review, state, annotator, client_id)

    def travel(
        self,
        kind: str,
        image_id: int,
        track: str,
        base_version: int,
        annotator: str | None,
        client_id: str | None = None,
    ) -> dict[str, Any]:
        """Undo or redo (``kind``); 409 when there is nothing to undo / redo."""
        annotator = check_annotator(annotator)
        row = self.store.image(image_id)
        go = self.store.undo if kind == "undo" else self.store.redo
        with self._lock_of(image_id, track):
            head = go(image_id, track, base_version, annotator, client_id)
        return self._object(row, head)

    def suggest(self, image_id: int, track: str, box: list[float] | None = None) -> dict[str, Any]:
        """Run the network on the image and store its suggestion (the new prior): for the
        detector's best face, or for the face box ``box`` ``[x, y, w, h]`` the annotator
        chose (another face of a group photo, or one the detector missed)."""
        row = self.store.image(image_id)
        chosen = None
        if box is not None:
            x, y, w, h = (float(v) for v in box)
            if not all(math.isfinite(v) for v in (x, y, w, h)) or w < 8 or h < 8:
                raise InputError(f"box: [x, y, w, h] with w, h >= 8 px expected, got {box}")
            if x + w <= 0 or y + h <= 0 or x >= row.width or y >= row.height:
                raise InputError(f"box: {box} lies outside the {row.width} x {row.height} image")
            chosen = (x, y, w, h)
        self.store.set_suggestion(image_id, self.suggester(self.project.image_path(row), chosen))
        return self.annotation(image_id, track)

    def add_image(self, data: bytes, name: str, suggest: bool = False) -> dict[str, Any]:
        """Add an uploaded photo (checked as ``init`` checks them); an image whose content
        the project has is not added again (``added: false``)."""
        staged = stage_image(data, name, self.project.root / IMAGES_DIR)
        existing = self.store.image_by_sha(staged.sha256)
        added = []
        if existing is None:
            extra = {}
            if suggest:
                extra[staged.sha256] = self.suggester(self.project.root / IMAGES_DIR / staged.file)
            added = self.store.add_images([staged], extra)
        row = added[0] if added else self.store.image_by_sha(staged.sha256)
        assert row is not None
        return {
            "id": row.id,
            "file": row.file,
            "original_name": row.original_name,
            "width": row.width,
            "height": row.height,
            "added": bool(added),
        }


def _points_68(points: Any) -> list[list[float] | None]:
    """68 points, each ``[x, y]`` (finite) or ``None``."""
    if not isinstance(points, list) or len(points) != 68:
        n = len(points) if isinstance(points, list) else type(points).__name__
        raise InputError(f"points: expected a list of 68 [x, y] or null, got {n}")
    out: list[list[float] | None] = []
    for i, p in enumerate(points):
        if p is None:
            out.append(None)
            continue
        ok = (
            isinstance(p, list | tuple)
            and len(p) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
            and all(math.isfinite(v) for v in p)
        )
        if not ok:
            raise InputError(f"points: point {i} must be [x, y] (finite numbers) or null: {p!r}")
        out.append([float(p[0]), float(p[1])])
    return out
