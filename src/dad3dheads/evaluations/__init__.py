"""The paper's outside evaluations: BIWI head pose, NoW and Stirling/ESRC face shape.

Each protocol reads its dataset's own files (:mod:`.biwi`, :mod:`.now`,
:mod:`.stirling`), compares predictions with the ground truth as the
protocol's published code does, and returns an
:class:`~.report.EvaluationResult` (tables, per-sample rows, what was not
scored). Numpy and scipy only: the scan-to-mesh distance (:mod:`.surface`)
and the alignments (:mod:`.alignment`) need no compiled mesh library.
``docs/evaluations.md`` has the commands and the protocols' details.
"""

from .alignment import Similarity, refine_to_surface, umeyama
from .biwi import (
    BiwiDataset,
    angles_to_biwi_matrix,
    biwi_matrix_to_angles,
    biwi_matrix_to_rotation,
    read_biwi,
    rotation_to_biwi_matrix,
)
from .biwi_score import read_biwi_frames, read_biwi_predictions, score_biwi
from .landmarks import NOW_LANDMARK_NAMES, NOW_LANDMARKS_68, landmarks_from_embedding
from .meshio import Mesh, read_mesh
from .now import NowLayout, read_image_list, score_now
from .report import EvaluationResult, evaluation_summary, write_evaluation_report
from .shape import ShapeSettings, face_crop, score_scan
from .stirling import StirlingLayout, read_views, score_stirling
from .surface import SurfaceDistance, closest_points_on_triangles

__all__ = [
    "NOW_LANDMARKS_68",
    "NOW_LANDMARK_NAMES",
    "BiwiDataset",
    "EvaluationResult",
    "Mesh",
    "NowLayout",
    "ShapeSettings",
    "Similarity",
    "StirlingLayout",
    "SurfaceDistance",
    "angles_to_biwi_matrix",
    "biwi_matrix_to_angles",
    "biwi_matrix_to_rotation",
    "closest_points_on_triangles",
    "evaluation_summary",
    "face_crop",
    "landmarks_from_embedding",
    "read_biwi",
    "read_biwi_frames",
    "read_biwi_predictions",
    "read_image_list",
    "read_mesh",
    "read_views",
    "refine_to_surface",
    "rotation_to_biwi_matrix",
    "score_biwi",
    "score_now",
    "score_scan",
    "score_stirling",
    "umeyama",
    "write_evaluation_report",
]
