#!/bin/bash
# Outputs to compare before and after a refactor (issue 25): predict JSON/OBJ on the
# two public-domain demo photos in several modes, a predict-dataset submission of a
# fixed synthetic split and its benchmark score. The synthetic split itself (ds/) is
# a synth output to compare too.
#
#   tools/refactor_outputs.sh OUT [SRC]
#
# SRC: a source tree to run (e.g. a `git worktree` of the old commit's src/), default
# the installed package. Compare two OUT folders with `diff -r OUT1 OUT2` (the
# overlay PNGs and JSON files should be byte-identical where the arithmetic is).
set -euo pipefail
OUT=$(realpath -m "$1"); SRC=${2:+$(realpath "$2")}
mkdir -p "$OUT"; cd "$OUT"
dad3d() { PYTHONPATH=${SRC:-} python -m dad3dheads.cli.main "$@"; }
python - <<'PY'
import shutil, matplotlib.cbook as c, numpy as np, skimage.data
from PIL import Image
Image.fromarray(np.asarray(skimage.data.astronaut())).save("astronaut.png")
shutil.copy(c.get_sample_data("grace_hopper.jpg", asfileobj=False), "grace_hopper.jpg")
PY
[ -d ds ] || dad3d synth --out ds --test 12 --seed 4242 --size 160 160 --no-progress >/dev/null
dad3d predict astronaut.png grace_hopper.jpg --out p_default --no-progress >/dev/null
dad3d predict astronaut.png grace_hopper.jpg --out p_noflip --no-flip --no-progress >/dev/null
dad3d predict astronaut.png grace_hopper.jpg --out p_tta --shift 2 --zoom 0.9,1,1.1 --focal 800 --no-progress >/dev/null
dad3d predict astronaut.png --out p_synth --checkpoint synthetic --no-progress >/dev/null
dad3d predict astronaut.png grace_hopper.jpg --out p_fast --fast --no-progress >/dev/null
dad3d predict-dataset --dataset ds --out sub.json --no-progress >/dev/null
dad3d predict-dataset --dataset ds --out sub_tta.json --shift 2 --zoom 0.9,1 --landmarks head --no-progress >/dev/null
dad3d benchmark score --dataset ds --submission sub.json --head-model open --json --no-progress --workers 1 > score.json
echo "wrote $OUT"
