"""The DAD-3DHeads on-disk format (read, write, check, statistics) and the torch Dataset."""

from .check import Problem, check_dataset
from .format import (
    ATTRIBUTES,
    DATASET_DIR,
    SPLITS,
    Annotation,
    DatasetFormatError,
    Record,
    iter_samples,
    read_annotation,
    read_split,
    resolve_root,
)
from .stats import dataset_stats, plot_stats
from .writer import prepare_dataset_dir, write_sample, write_split

__all__ = [
    "ATTRIBUTES",
    "DATASET_DIR",
    "SPLITS",
    "Annotation",
    "DatasetFormatError",
    "Problem",
    "Record",
    "check_dataset",
    "dataset_stats",
    "iter_samples",
    "plot_stats",
    "prepare_dataset_dir",
    "read_annotation",
    "read_split",
    "resolve_root",
    "write_sample",
    "write_split",
]
