"""Exporting a project's fits as a DAD-3DHeads dataset split (``data/writer.py``).

Each fitted image of a track marked ``done`` (every fitted image with
``only_done=False``: ``dad3d annotate export --all``) becomes one sample, named by
the image's content (its file stem): the photo (as displayed, PNG), the fitted mesh in model space
(shape, expression and jaw applied), the dataset's ``model_view_matrix`` and
``projection_matrix`` of the fit's pinhole camera
(:meth:`~dad3dheads.fitting.HeadFit.model_view`, :meth:`~dad3dheads.fitting.HeadFit.projection`),
the head box as ``dad3d synth`` writes it (the head vertices' projected extent,
clamped to the image) and the attributes the annotator set. The split is staged
and swapped in whole (:class:`~dad3dheads.data.writer.StagedSplits`): an
interrupted export leaves the dataset as it was. ``dad3d dataset check ROOT
--head-model <the project's>`` passes on the result.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from ..data.format import Annotation, Record
from ..data.images import load_rgb
from ..data.writer import StagedSplits, write_sample
from ..errors import InputError
from .head import HeadContext, shared_head
from .project import Project
from .store import ImageRow

__all__ = ["ExportReport", "export_project"]


@dataclass
class ExportReport:
    """What :func:`export_project` wrote, and why images were left out."""

    split_file: Path | None = None
    written: list[str] = field(default_factory=list)
    #: ``{image file: reason}``
    skipped: dict[str, str] = field(default_factory=dict)


def export_project(
    project: str | Path | Project,
    out_root: str | Path,
    split: str = "train",
    only_done: bool = True,
    track: str = "main",
    overwrite: bool = False,
    head_model: str | None = None,
) -> ExportReport:
    """Write the fits of ``track`` as ``out_root/DAD-3DHeadsDataset/<split>`` (module
    docstring).

    Args:
        only_done: only images whose status is ``done`` (the default; ``False``: every
            fitted image, in progress included).
        overwrite: replace the split if it exists (otherwise an error).
        head_model: the head model to rebuild the meshes with (default the project's).

    Raises:
        InputError: no image to export (the reasons named), an existing split without
            ``overwrite``, or an image that changed on disk.
    """
    proj = project if isinstance(project, Project) else Project.open(project)
    heads = proj.store.heads(track)
    report = ExportReport()
    todo = []
    for row in proj.store.images():
        _, state = heads.get(row.id, (0, {"status": "todo", "fit": None}))
        reason = _skip_reason(state, only_done)
        if reason is None:
            todo.append((row, state))
        else:
            report.skipped[row.file] = reason
    if not todo:
        _nothing(proj, track, report)
    head = shared_head(head_model or proj.head_model)
    out_root = Path(out_root)
    _check_writable(out_root)
    made = [p for p in (out_root, out_root / "DAD-3DHeadsDataset") if not p.exists()]
    try:
        with StagedSplits(out_root, [split], overwrite=overwrite) as staged:
            records = []
            for row, state in todo:
                record = _sample(proj, head, staged.dir, split, row, state, report)
                if record is not None:
                    records.append(record)
            if not records:
                _nothing(proj, track, report)
            report.split_file = staged.commit({split: records})[split]
    except OSError as exc:  # the staging folder's name is ours, not the user's: name theirs
        _remove_empty(made)
        raise InputError(f"{out_root}: cannot write the export ({exc.strerror or exc})") from None
    except BaseException:
        _remove_empty(made)  # a failed export leaves no empty dataset folder behind
        raise
    return report


def _check_writable(out_root: Path) -> None:
    """``out_root`` (or the nearest folder above it that exists) must be writable."""
    probe = out_root
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{out_root}: {probe} is not a folder")
    if not os.access(probe, os.W_OK):
        raise InputError(f"{out_root}: {probe} is not writable")


def _remove_empty(made: list[Path]) -> None:
    """The folders an export made, removed again if they are empty (deepest first)."""
    for p in sorted(made, key=lambda q: len(q.parts), reverse=True):
        with contextlib.suppress(OSError):
            p.rmdir()


def _sample(
    proj: Project,
    head: HeadContext,
    dataset_dir: Path,
    split: str,
    row: ImageRow,
    state: dict[str, Any],
    report: ExportReport,
) -> Record | None:
    """Write one image's sample; ``None`` (the reason in ``report``) if it has none."""
    fit = head.head_fit(state["fit"], row.width, row.height, f"image {row.id}'s fit")
    mesh = head.fitter.mesh(fit)
    box = head.bbox(fit, mesh)
    if not (box[2] > 0 and box[3] > 0):
        report.skipped[row.file] = "the fitted head lies outside the image"
        return None
    image = load_rgb(proj.image_path(row))
    if image.shape[:2] != (row.height, row.width):
        raise InputError(
            f"{proj.image_path(row)}: {image.shape[1]}x{image.shape[0]}, the project "
            f"recorded {row.width}x{row.height}: the copy was changed"
        )
    item_id = Path(row.file).stem
    annotation = Annotation(mesh, fit.model_view(), fit.projection())
    attributes = dict(state.get("attributes") or {})
    record = write_sample(dataset_dir, split, item_id, image, annotation, box, attributes)
    report.written.append(item_id)
    return record


def _nothing(proj: Project, track: str, report: ExportReport) -> NoReturn:
    why = "; ".join(f"{k}: {v}" for k, v in report.skipped.items()) or "no images"
    raise InputError(f"{proj.root}: nothing to export from track {track!r} ({why})")


def _skip_reason(state: dict[str, Any], only_done: bool) -> str | None:
    if only_done and state.get("status") != "done":
        return f"status {state.get('status')!r}, not 'done'"
    if state.get("fit") is None:
        return "not fitted"
    return None
