"""Prediction on a Ray cluster: ``dad3d predict --ray`` and ``predict-dataset --ray``.

The same pipeline as the local run, spread over Ray workers (``docs/scale.md``):

* the driver lists the inputs and chooses every output name (the local run's
  :func:`~dad3dheads.inference.batch.output_names`), then cuts the work into groups
  of ``batch_size`` consecutive inputs, the batches the local run would make;
* a Ray Data pipeline hands the groups to a pool of actors (``map_batches`` with an
  :class:`ray.data.ActorPoolStrategy`): each actor loads the model once and predicts
  its groups, reading each image where it is (a path every worker can open: a shared
  file system on a cluster) and writing its outputs itself, with the local run's
  writer (all of an image's files moved in together, fsynced);
* only a short status per image comes back to the driver, which shows the progress
  on stderr.

**Resume.** A run that is stopped (killed, a node lost) and started again with the
same inputs and output skips what is already written: an image whose JSON, meshes and
overlay are all in ``OUT`` (:func:`photo_written`), a dataset part already in the
submission's parts folder. ``OUT/.dad3d-ray.json`` records the model and settings of
the run that wrote there: a run with other settings is refused, never mixed in.

Results equal the local run's: the same crops, the same model, the same batches (a
group is a local batch). Where a resumed run's groups are cut short by the images
already written, a batch holds fewer images than the local run's; the JSON is written
at the local run's precision all the same.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import InputError
from .extras import require
from .io import atomic_write_json, shown_path

if TYPE_CHECKING:
    from .inference.predictor import Predictor

__all__ = [
    "MANIFEST",
    "PredictorSpec",
    "RayReport",
    "photo_written",
    "predict_dataset_ray",
    "predict_ray",
    "start_ray",
]

#: the file in a Ray run's output folder that records its model and settings
MANIFEST = ".dad3d-ray.json"


def _sha256(path: Path) -> str:
    """A checkpoint's content hash: what a run record names its model by."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def start_ray(address: str = "local", workers: int | None = None) -> None:
    """Connect to the Ray cluster at ``address`` (``ray://HOST:10001``, ``HOST:6379`` or
    ``auto``), or with ``"local"`` start one on this machine with ``workers`` CPUs
    (default: all of them). Does nothing when this process is already connected."""
    require("scale", "--ray (dad3dheads.scale)")
    import ray

    if ray.is_initialized():
        return
    # dad3d's own progress bar and messages on stderr; Ray's only when something is wrong
    quiet: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.ERROR}
    if address == "local":
        ray.init(num_cpus=workers or os.cpu_count() or 1, **quiet)
    else:
        try:
            ray.init(address=address, logging_level=logging.ERROR)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise InputError(f"--ray {address}: cannot reach a Ray cluster there ({exc})") from None


@dataclass(frozen=True)
class PredictorSpec:
    """What a worker needs to make the driver's :class:`~dad3dheads.inference.Predictor`:
    plain values only (it is sent to every worker).

    Attributes:
        checkpoint: a checkpoint file or a shipped model's name (``"fast"`` brings its
            preset settings, as :meth:`Predictor.load` does).
        settings: :class:`Predictor` keyword arguments (the test-time views, backend,
            jaw, focal length, detection size...), over the preset's.
        score_threshold: the face detector's threshold; ``None``: the detector's own
            default.
    """

    checkpoint: str | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    score_threshold: float | None = None

    def build(self) -> Predictor:
        """The predictor (the model loaded, the detector made)."""
        from .inference import Predictor, RetinaFaceDetector

        settings = dict(self.settings)
        if self.score_threshold is not None:
            settings["detector"] = RetinaFaceDetector(score_threshold=self.score_threshold)
        return Predictor.load(self.checkpoint, **settings)

    def identity(self) -> dict[str, Any]:
        """What a run's outputs depend on: the checkpoint's content hash and the settings
        (``OUT/.dad3d-ray.json``)."""
        from .inference.default_model import resolve_checkpoint

        return {
            "checkpoint_sha256": _sha256(Path(resolve_checkpoint(self.checkpoint or "default"))),
            "settings": json.loads(json.dumps(asdict(self)["settings"], default=str)),
            "score_threshold": self.score_threshold,
        }


@dataclass
class RayReport:
    """A Ray run's outcome.

    Attributes:
        written: per image predicted now: ``{"input", "heads",
            "files"}``.
        skipped: the inputs found already written (resume).
        failed: ``{"input", "error"}`` per image that could not be predicted.
    """

    written: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[dict[str, str]] = field(default_factory=list)


def photo_written(out: Path, name: str) -> bool:
    """Whether ``out`` holds every file of image ``name``'s prediction: its JSON, one
    mesh per head it lists, and its overlay (a run stopped while moving them in leaves
    an image with some; it is predicted again)."""
    try:
        heads = json.loads((out / f"{name}.json").read_bytes())["heads"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    files = [f"{name}_overlay.png", *(f"{name}_{k}.obj" for k in range(len(heads)))]
    return all((out / f).is_file() for f in files)


def _check_manifest(folder: Path, identity: dict[str, Any]) -> None:
    """Refuse a folder written with another model or settings; record them otherwise."""
    path = folder / MANIFEST
    if path.is_file():
        try:
            before = json.loads(path.read_bytes())
        except ValueError:
            raise InputError(f"{path}: not a dad3d run record (remove it to start over)") from None
        if before != identity:
            raise InputError(
                f"{folder}: holds predictions of another model or other settings ({path}); "
                "use a new output folder, or remove it to start over"
            )
        return
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, identity)


def _progress(total: int, done: int, what: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=done,
        unit=what,
        desc="predict (ray)",
        disable=not enabled,
        file=sys.stderr,
    )


def _groups(indices: Sequence[int], size: int) -> Iterator[list[int]]:
    """``indices`` (sorted) cut where the local run's batches of ``size`` are cut."""
    group: list[int] = []
    for i in indices:
        if group and i // size != group[0] // size:
            yield group
            group = []
        group.append(i)
    if group:
        yield group


class _PhotoWorker:
    """A Ray actor: the model loaded once; a batch of groups in, their statuses out."""

    def __init__(self, spec: PredictorSpec, out: str, batch_size: int, boxes: Any, box_kind: str):
        self.predictor = spec.build()
        self.out = Path(out)
        self.batch_size = batch_size
        self.boxes = boxes
        self.box_kind = box_kind

    def __call__(self, batch: dict[str, Any]) -> dict[str, Any]:
        from .inference.batch import predict_files

        results = []
        for group in batch["group"]:
            items = json.loads(str(group))
            files = [Path(p) for p, _, _, _ in items]
            statuses: list[dict[str, Any]] = []
            for r in predict_files(
                self.predictor,
                files,
                self.out,
                [n for _, n, _, _ in items],
                boxes=self.boxes,
                box_kind=self.box_kind,
                batch_size=self.batch_size,
                shown=[s for _, _, s, _ in items],
            ):
                given = items[len(statuses)][3]  # predict_files yields in the files' order
                if r.prediction is None:
                    statuses.append({"input": given, "error": str(r.error)})
                else:
                    statuses.append(
                        {
                            "input": given,
                            "heads": len(r.prediction.heads),
                            "files": [p.name for p in r.files],
                        }
                    )
            results.append(json.dumps(statuses))
        return {"status": results}


def _run_groups(
    worker: type, groups: list[str], args: tuple[Any, ...], workers: int
) -> Iterator[list[dict[str, Any]]]:
    """Each group's statuses, as the actors finish them."""
    import ray.data

    logging.getLogger("ray.data").setLevel(logging.ERROR)
    ctx = ray.data.DataContext.get_current()
    ctx.enable_progress_bars = False
    ctx.print_on_execution_start = False
    ds = ray.data.from_items([{"group": g} for g in groups], override_num_blocks=len(groups))
    done = ds.map_batches(
        worker,
        fn_constructor_args=args,
        batch_size=1,
        compute=ray.data.ActorPoolStrategy(size=workers),
        num_cpus=1,
    )
    for row in done.iter_rows():
        yield json.loads(row["status"])


def predict_ray(
    inputs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    spec: PredictorSpec | None = None,
    *,
    address: str = "local",
    workers: int = 2,
    batch_size: int = 8,
    boxes: Sequence[tuple[float, float, float, float]] | None = None,
    box_kind: str = "face",
    progress: bool = True,
) -> RayReport:
    """``dad3d predict INPUTS --out OUT --ray ADDRESS``: every image of ``inputs`` (files
    and folders) predicted by ``workers`` Ray actors, each image's JSON, meshes and
    overlay written to ``out`` under the local run's names; images already written there
    by an earlier run with the same model and settings are skipped (module docstring).

    ``spec``: the predictor (default: the shipped default model with ``dad3d predict``'s
    settings); ``boxes``: the same face or head boxes for every image instead of the
    detector. Photos only: a video is tracked frame by frame in one process (``dad3d
    predict`` without ``--ray``); here it is a file that cannot be read as an image.
    """
    from .inference.batch import output_names
    from .io import collect_images

    require("scale", "--ray (dad3dheads.scale)")
    if workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    spec = spec or PredictorSpec(settings={"torch_threads": 1, "device": "cpu"})
    files = collect_images(list(inputs))
    names = output_names(files)
    out_dir = Path(out).resolve()
    spec.build()  # the settings checked (and an ONNX export made) here, not in every worker
    _check_manifest(out_dir, spec.identity())
    report = RayReport()
    todo = []
    for i, (f, n) in enumerate(zip(files, names, strict=True)):
        if photo_written(out_dir, n):
            report.skipped.append(str(f))
        else:
            todo.append(i)
    groups = [
        json.dumps(
            [(str(files[i].resolve()), names[i], shown_path(files[i]), str(files[i])) for i in g]
        )
        for g in _groups(todo, batch_size)
    ]
    bar = _progress(len(files), len(report.skipped), "img", progress)
    if groups:
        start_ray(address, workers)
        args = (spec, str(out_dir), batch_size, list(boxes) if boxes else None, box_kind)
        for statuses in _run_groups(_PhotoWorker, groups, args, workers):
            for s in statuses:
                if "error" in s:
                    report.failed.append(s)
                else:  # the files under OUT as given, as the local run names them
                    s["files"] = [str(Path(out) / f) for f in s["files"]]
                    report.written.append(s)
            bar.update(len(statuses))
    bar.close()
    return report


class _DatasetWorker:
    """A Ray actor for ``predict-dataset``: the model (and its ONNX session) loaded once;
    each group of samples predicted and written as one part of the submission."""

    def __init__(self, checkpoint: str, root: str, split: str, parts: str, options: dict[str, Any]):
        from .inference.onnx_backend import OnnxNetwork
        from .model.checkpoint import load_model

        self.model = load_model(checkpoint)
        options = dict(options)
        onnx = options.pop("onnx", None)
        backend = options.pop("backend", "torch")
        self.network = OnnxNetwork.for_model(self.model, onnx) if backend == "onnx" else None
        self.root, self.split, self.parts, self.options = root, split, Path(parts), options

    def __call__(self, batch: dict[str, Any]) -> dict[str, Any]:
        import orjson

        from .inference.dataset import predict_dataset
        from .io import atomic_write_bytes

        results = []
        for group in batch["group"]:
            number, indices = json.loads(str(group))
            sub = predict_dataset(
                self.model,
                self.root,
                self.split,
                indices=indices,
                network=self.network,
                **self.options,
            )
            atomic_write_bytes(self.parts / f"part-{number:06d}.json", orjson.dumps(sub))
            results.append(json.dumps([{"part": number, "samples": len(sub)}]))
        return {"status": results}


def predict_dataset_ray(
    checkpoint: str | None,
    root: str | os.PathLike[str],
    split: str,
    out: str | os.PathLike[str],
    *,
    address: str = "local",
    workers: int = 2,
    batch_size: int = 32,
    backend: str = "torch",
    onnx: str | None = None,
    progress: bool = True,
    **options: Any,
) -> dict[str, Any]:
    """``dad3d predict-dataset ... --ray ADDRESS``: the split's samples predicted by
    ``workers`` Ray actors in parts of ``batch_size`` samples (the local run's
    batches), each part written to ``OUT.parts/`` as it is done, then the submission
    ``out`` written from them in the split's order and the parts removed. A run stopped
    and started again predicts only the parts not yet written.

    ``options``: :func:`~dad3dheads.inference.dataset.predict_dataset`'s test-time
    settings (``focal``, ``flip``, ``landmarks``, ``zooms``, ``shift``). Returns the
    submission (as :func:`~dad3dheads.inference.dataset.predict_dataset` does).
    """
    import shutil

    import orjson

    from .data.format import read_split, resolve_root
    from .inference.dataset import write_submission
    from .inference.default_model import resolve_checkpoint

    require("scale", "--ray (dad3dheads.scale)")
    if workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    ckpt = str(resolve_checkpoint(checkpoint))
    dataset_dir = resolve_root(Path(root))
    records = read_split(dataset_dir, split)  # fail early, with the file named
    n = len(records)
    out_path = Path(out).resolve()
    parts = out_path.with_name(out_path.name + ".parts")
    settings = {"batch_size": batch_size, "backend": backend, "onnx": onnx, **options}
    identity = {
        "checkpoint_sha256": _sha256(Path(ckpt)),
        "dataset": str(dataset_dir.resolve()),
        "split": split,
        "samples": n,
        "settings": json.loads(json.dumps(settings, default=str)),
    }
    _check_manifest(parts, identity)
    numbers = range((n + batch_size - 1) // batch_size)
    todo = [k for k in numbers if not (parts / f"part-{k:06d}.json").is_file()]
    if backend == "onnx":  # the graph exported once, here, not by every worker
        from .inference.onnx_backend import OnnxNetwork
        from .model.checkpoint import load_model

        OnnxNetwork.for_model(load_model(ckpt), onnx)
    bar = _progress(n, (len(numbers) - len(todo)) * batch_size, "img", progress)
    if todo:
        start_ray(address, workers)
        groups = [
            json.dumps([k, list(range(k * batch_size, min((k + 1) * batch_size, n)))]) for k in todo
        ]
        args = (ckpt, str(dataset_dir), split, str(parts), settings)
        for statuses in _run_groups(_DatasetWorker, groups, args, workers):
            bar.update(sum(int(s["samples"]) for s in statuses))
    bar.close()
    sub: dict[str, Any] = {}
    for k in numbers:
        path = parts / f"part-{k:06d}.json"
        try:
            sub.update(orjson.loads(path.read_bytes()))
        except (OSError, orjson.JSONDecodeError) as exc:
            raise InputError(
                f"{path}: a part of this run cannot be read ({exc}); remove it"
            ) from None
    if len(sub) != n:
        raise InputError(f"{parts}: the parts hold {len(sub)} samples, the split {n}")
    write_submission(sub, out_path)
    shutil.rmtree(parts)
    return sub
