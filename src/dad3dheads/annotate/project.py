"""An annotation project on disk: ``project.json``, the store and the copied photos.

::

    PROJECT/
      project.json                  head model, creation time, format version
                                    (a PostgreSQL project: its database URL, no password)
      annotations.sqlite            the store (:mod:`.store`), unless on PostgreSQL
      images/<sha256[:16]>.<ext>    copies of the photos, named by their content

A project made with ``database=`` (``init --database postgresql://...``) keeps its store
in that PostgreSQL database: ``project.json`` keeps the URL without its password
(``database``) and the id the database's store must carry (``store_id``). Opening it
takes the URL from, first, the ``database`` argument (``--database``), then
``DAD3D_DATABASE_URL``, then ``project.json``; a password comes with the URL given, or
from libpq's ``PGPASSWORD``, ``~/.pgpass`` or a service file.

Photos are copied (the project does not depend on where they came from) and
named by content, so adding the same photo twice adds it once and a re-run of
``init`` adds only what is new. Every photo is decoded before anything is
written (:func:`check_image`: a readable image, within :data:`MAX_IMAGE_BYTES`
and :data:`MAX_IMAGE_PIXELS`, at least :data:`MIN_IMAGE_SIDE` pixels a side);
one bad file stops ``init`` with an error naming it and leaves the project as it
was. Sizes and coordinates are those of the photo as displayed (its EXIF
orientation applied), as ``dad3d predict`` reads it and browsers show it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import InputError
from ..io import atomic_write_bytes, atomic_write_json, collect_images, shown_path, staged_dir
from .database import DATABASE_ENV, is_database_url, redact
from .store import ImageRow, Store, now

__all__ = [
    "IMAGES_DIR",
    "MAX_IMAGE_BYTES",
    "MAX_IMAGE_PIXELS",
    "MIN_IMAGE_SIDE",
    "PROJECT_FILE",
    "STORE_FILE",
    "InitReport",
    "Project",
    "check_database_url",
    "check_image",
    "init_project",
    "stage_image",
]

log = logging.getLogger(__name__)

PROJECT_FILE = "project.json"
STORE_FILE = "annotations.sqlite"
IMAGES_DIR = "images"
#: what ``project.json`` says it is, and the layout's version
FORMAT, FORMAT_VERSION = "dad3d-annotate", 1
_SUFFIX_OF_FORMAT = {"JPEG": ".jpg", "PNG": ".png", "BMP": ".bmp", "WEBP": ".webp", "TIFF": ".tif"}
#: the largest photo file a project takes (bytes)
MAX_IMAGE_BYTES = 64 * 1024 * 1024
#: the most pixels a photo may have (50 MP: a full-frame camera's largest)
MAX_IMAGE_PIXELS = 50_000_000
#: the shortest side a photo may have (pixels)
MIN_IMAGE_SIDE = 16


@dataclass
class Project:
    """An opened project (:meth:`open`)."""

    root: Path
    meta: dict[str, Any]
    store: Store

    @classmethod
    def open(cls, root: str | Path, database: str | None = None) -> Project:
        """Open ``root``; an error names what is missing or wrong.

        Args:
            database: (a PostgreSQL project) the database URL to use instead of
                ``DAD3D_DATABASE_URL`` or the one ``project.json`` keeps (which has no
                password); refused for a project whose store is its SQLite file.
        """
        root = Path(root)
        meta_path = root / PROJECT_FILE
        try:
            meta = json.loads(meta_path.read_text())
        except FileNotFoundError:
            raise InputError(
                f"{root}: not an annotation project (no {PROJECT_FILE}; make one with "
                "dad3d annotate init)"
            ) from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{meta_path}: unreadable ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise InputError(f"{meta_path}: not a dad3d annotation project file")
        if meta.get("format_version") != FORMAT_VERSION:
            raise InputError(
                f"{meta_path}: format version {meta.get('format_version')!r}; this dad3d "
                f"reads version {FORMAT_VERSION}"
            )
        if not isinstance(meta.get("head_model"), str) or not meta["head_model"]:
            raise InputError(f"{meta_path}: 'head_model' must name the project's head model")
        return cls(root, meta, _open_store(root, meta, database))

    @property
    def database(self) -> str | None:
        """The PostgreSQL URL ``project.json`` keeps (no password), or None (SQLite)."""
        value = self.meta.get("database")
        return str(value) if value else None

    @property
    def head_model(self) -> str:
        return str(self.meta["head_model"])

    @property
    def name(self) -> str:
        return self.root.resolve().name

    def image_path(self, row: ImageRow) -> Path:
        return self.root / IMAGES_DIR / row.file

    def close(self) -> None:
        self.store.close()


def _open_store(root: Path, meta: dict[str, Any], database: str | None) -> Store:
    """The project's store: its SQLite file, or the database ``project.json`` names
    (``database``, then ``DAD3D_DATABASE_URL``, then the URL kept there)."""
    kept = meta.get("database")
    if not kept:
        if database is not None:
            raise InputError(
                f"{root}: the project keeps its annotations in {STORE_FILE}, not in a "
                f"database; --database is for projects made with init --database (given "
                f"{redact(database)})"
            )
        return Store(root / STORE_FILE)
    if not isinstance(kept, str):
        raise InputError(f"{root / PROJECT_FILE}: 'database' must be a postgresql:// URL")
    if database is not None:
        url, source = database, "--database"
    elif os.environ.get(DATABASE_ENV):
        url, source = os.environ[DATABASE_ENV], DATABASE_ENV
    else:
        url, source = kept, f"{root / PROJECT_FILE}: 'database'"
    check_database_url(url, source)
    return Store(url, project_id=str(meta.get("store_id") or "") or None)


def check_database_url(url: str, source: str = "--database") -> None:
    """Refuse a store location that is not a ``postgresql://`` URL (shown without its
    password), naming where it came from (``source``)."""
    if not is_database_url(url):
        raise InputError(
            f"{source}: expected a postgresql://USER@HOST[:PORT]/DBNAME URL, got {redact(url)!r}"
        )


@dataclass
class InitReport:
    """What :func:`init_project` did."""

    project: Path
    added: list[ImageRow] = field(default_factory=list)
    already_present: int = 0
    suggested: int = 0
    no_face: int = 0


def check_image(path: Path, name: str | None = None) -> tuple[int, int, str]:
    """Decode the photo at ``path`` (as displayed) and return ``(width, height, suffix)``,
    the suffix from its content; an :class:`~dad3dheads.errors.InputError` names ``name``
    (default the path) and says why it is refused."""
    from PIL import Image

    from ..data.images import load_rgb

    label = str(path) if name is None else name
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f"{label}: cannot read ({exc.strerror or exc})") from None
    if size > MAX_IMAGE_BYTES:
        raise InputError(
            f"{label}: {size:,} bytes, more than the {MAX_IMAGE_BYTES:,} a photo may have"
        )
    try:
        with Image.open(path) as im:
            fmt = im.format or ""
    except Exception as exc:  # every PIL refusal of a file: load_rgb below says it too
        # PIL names the file it read: an upload's is a staging copy on the server
        why = str(exc).replace(str(path), label)
        raise InputError(f"{label}: cannot read as an image ({why})") from None
    if fmt not in _SUFFIX_OF_FORMAT:
        known = ", ".join(_SUFFIX_OF_FORMAT)
        raise InputError(f"{label}: a {fmt or 'unknown'} image; a project takes {known}")
    try:
        image = load_rgb(path, max_pixels=MAX_IMAGE_PIXELS)
    except InputError as exc:
        raise InputError(str(exc).replace(str(path), label, 1)) from None
    height, width = image.shape[:2]
    if min(width, height) < MIN_IMAGE_SIDE:
        raise InputError(
            f"{label}: {width} x {height} pixels; a photo needs at least {MIN_IMAGE_SIDE} a side"
        )
    return int(width), int(height), _SUFFIX_OF_FORMAT[fmt]


def stage_image(data: bytes, original_name: str, images_dir: Path) -> ImageRow:
    """Check an image's bytes and write its content-named copy into ``images_dir`` (no
    store row: the caller inserts it). Raises before writing anything if it is refused."""
    if len(data) > MAX_IMAGE_BYTES:
        raise InputError(
            f"{original_name}: {len(data):,} bytes, more than the {MAX_IMAGE_BYTES:,} a photo "
            "may have"
        )
    images_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".incoming-", dir=images_dir)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        width, height, suffix = check_image(Path(tmp), original_name)
        sha = hashlib.sha256(data).hexdigest()
        file = f"{sha[:16]}{suffix}"
        atomic_write_bytes(images_dir / file, data)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return ImageRow(0, file, sha, original_name, width, height, now())


def _new_project(
    root: Path,
    head_model: str,
    num_vertices: int,
    database: str | None = None,
    store_id: str | None = None,
) -> None:
    """Write ``project.json`` and the empty store into a new folder, moved into place
    whole (a failed init leaves no half-made project; on PostgreSQL it may leave an empty
    store, which the next init of a project there takes over)."""
    try:
        staged = staged_dir(root, replace=False)
    except OSError as exc:
        raise InputError(f"{root}: cannot make the project there ({exc.strerror or exc})") from None
    tmp = staged.tmp
    try:
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "head_model": head_model,
            "num_vertices": num_vertices,
            "created_at": now(),
            "created_by": f"dad3d {__version__}",
        }
        if database is not None:
            sid = store_id or uuid.uuid4().hex
            meta["database"] = redact(database)  # never the password
            meta["store_id"] = sid
            Store(database, create=True, project_id=sid).close()
        atomic_write_json(tmp / PROJECT_FILE, meta)
        (tmp / IMAGES_DIR).mkdir()
        if database is None:
            Store(tmp / STORE_FILE, create=True).close()
        staged.commit()
    except OSError as exc:  # the staging folder's name is ours: name the user's
        staged.discard()
        raise InputError(f"{root}: cannot make the project there ({exc.strerror or exc})") from None
    except BaseException:
        staged.discard()
        raise


def init_project(
    path: str | Path,
    images: str | Path | Sequence[str | Path],
    head_model: str = "open",
    suggest: bool = True,
    checkpoint: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    database: str | None = None,
) -> InitReport:
    """Make a project at ``path`` (or add to it) from photos (a folder, files, or both).

    Every new photo is checked first (:func:`check_image`); then, with ``suggest``, the
    model (``checkpoint``, default the shipped one) pre-annotates each new photo
    (:class:`~dad3dheads.annotate.suggest.Suggester`); then the copies and their rows (and
    suggestions) are written, the rows in one transaction. An existing project keeps its
    head model: naming another is an error.

    ``database`` (a ``postgresql://`` URL) keeps a new project's store in that PostgreSQL
    database (empty, or holding this project's store) instead of ``annotations.sqlite``;
    ``project.json`` keeps the URL without its password. For an existing PostgreSQL
    project it is the URL to reach its database by (:meth:`Project.open`).
    """
    root = Path(path)
    if database is not None:
        check_database_url(database)
    files = collect_images(images)
    exists = (root / PROJECT_FILE).exists()
    store_id = None
    if exists:
        project = Project.open(root, database)
        if project.head_model != head_model:
            raise InputError(
                f"{root}: the project's head model is {project.head_model!r}, not {head_model!r}"
            )
        store: Store | None = project.store
    elif root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise InputError(f"{root}: exists and is not an annotation project; choose a new folder")
    else:
        store = None
    report = InitReport(root)
    pending = _check_new(files, store, report)
    if database is not None and not exists:
        # the database reached and made ready before the (slow) pre-annotation
        store_id = uuid.uuid4().hex
        Store(database, create=True, project_id=store_id).close()
    suggestions = _suggest_all(pending, head_model, checkpoint, report, progress) if suggest else {}
    if not pending:
        if not exists:
            _create(root, head_model, database, store_id)
        return report
    if not exists:
        _create(root, head_model, database, store_id)
        store = Project.open(root, database).store
    assert store is not None
    # a file name that is not UTF-8 is kept as text the store takes (\xNN for its bytes)
    rows: list[ImageRow] = []
    try:
        for p in pending:
            rows.append(stage_image(p.read_bytes(), shown_path(p.name), root / IMAGES_DIR))
        report.added = store.add_images(rows, suggestions)
    except BaseException:
        for r in rows:  # no copied image without its row in the store
            (root / IMAGES_DIR / Path(r.file).name).unlink(missing_ok=True)
        raise
    finally:
        store.close()
    return report


def _create(
    root: Path, head_model: str, database: str | None = None, store_id: str | None = None
) -> None:
    from .head import load_head

    data, _ = load_head(head_model)
    _new_project(root, head_model, int(data.num_vertices), database, store_id)


def _check_new(files: list[Path], store: Store | None, report: InitReport) -> list[Path]:
    """The files whose content the project lacks, each checked (refusals raise)."""
    pending: list[Path] = []
    seen: set[str] = set()
    for f in files:
        check_image(f)
        sha = hashlib.sha256(f.read_bytes()).hexdigest()
        if sha in seen or (store is not None and store.image_by_sha(sha) is not None):
            report.already_present += 1
            continue
        seen.add(sha)
        pending.append(f)
    return pending


def _suggest_all(
    files: list[Path],
    head_model: str,
    checkpoint: str | Path | None,
    report: InitReport,
    progress: Callable[[str], None] | None,
) -> dict[str, dict[str, Any]]:
    """``{sha256: suggestion}`` for each file (the model loaded once)."""
    if not files:
        return {}
    from .head import shared_head
    from .suggest import Suggester

    suggester = Suggester(shared_head(head_model), checkpoint)
    out: dict[str, dict[str, Any]] = {}
    for i, f in enumerate(files):
        s = suggester(f)
        out[hashlib.sha256(f.read_bytes()).hexdigest()] = s
        report.suggested += 1
        report.no_face += s["landmarks_68"] is None
        if progress is not None:
            progress(f"suggested {i + 1}/{len(files)}: {f.name}")
    return out
