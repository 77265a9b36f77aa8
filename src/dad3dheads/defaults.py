"""Names and defaults shared by the library and the command line.

Standard library only, so that ``dad3d --help`` and every subcommand's ``--help``
build their parsers without importing numpy, torch or Lightning. The modules
that own these values (``data.format``, ``headmodel``, ``inference.tta``) import
them from here, so there is one home for each.
"""

from __future__ import annotations

#: the dataset's folder inside a ROOT, as the published release names it
DATASET_DIR = "DAD-3DHeadsDataset"
#: the published splits
SPLITS = ("train", "val", "test")
#: environment variable holding the path of a user's FLAME pickle
FLAME_ENV = "DAD3D_FLAME"
#: environment variable holding the authors' index-file directory
ASSETS_ENV = "DAD3D_ASSETS"
#: where the network's 68 landmarks come from at inference: the mean of the mesh's and
#: the landmark head's, the mesh's, or the landmark head's
LANDMARK_SOURCES = ("fused", "mesh", "head")
#: the splits of AFLW's 21-point annotations file (``--protocol aflw21 --split``)
LANDMARK_SPLITS = ("train", "val", "all")
#: the layouts of real-photo landmark files (``dad3d dataset import-landmarks`` and
#: ``dad3d benchmark landmarks --protocol``; ``data.landmarks2d`` reads them)
LANDMARK_PROTOCOLS = ("generic", "ibug", "aflw2000-3d", "aflw21")
#: the largest fixed batch an ONNX export may have (every run of it is padded to that
#: many crops: 256 at 128 px is 50 MB of input; a dynamic graph takes any batch)
MAX_FIXED_BATCH = 256
#: the jaw line of predict's 68 landmarks: on the visible silhouette, or the head model's
#: fixed (3D-consistent) points (``dad3dheads.headmodel.contour``)
JAW_LINES = ("contour", "3d")
#: the suffixes of the images a folder is searched for (predict, annotate init, landmark
#: sets); a file named directly is read by its content whatever its suffix
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
#: the test-time zoom factors inference accepts
ZOOM_RANGE = (0.5, 2.0)
#: the test-time shifts (crop pixels) inference accepts
SHIFT_RANGE = (0.0, 16.0)
#: the test-time shift (crop pixels) of ``dad3d predict`` / ``predict-dataset`` and
#: :class:`~dad3dheads.inference.Predictor`: 0, one view (with the flip). Shifted
#: views add little accuracy for several times the time (docs/results.md has both)
DEFAULT_SHIFT = 0.0

# the synthetic-data engine's image limits (dad3dheads.synth.SynthConfig, dad3d synth)
#: the smallest image side (pixels): below it a head is a few pixels and its crop empty
MIN_SIZE = 32
#: the largest image side (pixels)
MAX_SIZE = 4096
#: the largest supersampling factor
MAX_ANTIALIAS = 8
#: the largest side of the supersampled render (image side x antialias), which sets the
#: memory one sample takes
MAX_RENDER_SIDE = 8192
#: the overlay video's shorter side at most, pixels (1080p): ``dad3d predict clip.mp4
#: --overlay-size`` and ``VideoOptions.overlay_size``
OVERLAY_SIZE = 1080
