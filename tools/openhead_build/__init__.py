"""Build-time code of the open head model: ``tools/build_openhead.py`` derives
``src/dad3dheads/openhead/data/openhead.npz`` from anny's CC0 assets with it.

Never shipped nor imported at run time: the package ``dad3dheads.openhead`` only
loads the built file. Stage 1 (:mod:`.anny_source`) reads anny (the
``build-openhead`` extra); stage 2 (:mod:`.build`: the shape and expression bases,
the five-joint rig of :mod:`.rig`, the topology assets of :mod:`.topology` with the
68 landmarks of :mod:`.landmarks` and the 191 keypoints of :mod:`.keypoint_regions`,
both on the surface queries of :mod:`.surface`) is numpy only.
"""
