"""Portrait synthesis (``dad3d synth --style portrait``): the same heads as the classic style
with dressing around them, ground truth unchanged, occlusion measured against the bare head,
deterministic, a valid dataset."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from dad3dheads.data import check_dataset
from dad3dheads.synth import SynthConfig, compose, make_bundle, sample_scene
from dad3dheads.synth.dressing import HAIR_STYLES
from dad3dheads.synth.scene import OCCLUSION_THRESHOLD

CFG = SynthConfig(width=128, height=128, seed=5, antialias=1, style="portrait")


@pytest.fixture(scope="module")
def portrait_bundle():
    return make_bundle(CFG)


@pytest.fixture(scope="module")
def classic_bundle():
    return make_bundle(SynthConfig(width=128, height=128, seed=5, antialias=1))


def test_portraits_keep_the_classic_heads_and_ground_truth(portrait_bundle, classic_bundle):
    pb, info, _ = portrait_bundle
    cb, _, _ = classic_bundle
    for i in range(4):
        c = sample_scene(5, "train", i, model_info=info)
        p = sample_scene(5, "train", i, model_info=info, style="portrait")
        assert c.euler_deg == p.euler_deg and np.array_equal(c.shape, p.shape)
        rc, rp = compose(c, cb, 128, 128, 1), compose(p, pb, 128, 128, 1)
        np.testing.assert_array_equal(rc.annotation.vertices, rp.annotation.vertices)
        np.testing.assert_array_equal(rc.annotation.model_view, rp.annotation.model_view)
        assert rc.bbox == rp.bbox  # the head box is the head model's, hair or not
        assert not np.array_equal(rc.image, rp.image)
        # the head mask is the bare head's in both
        np.testing.assert_array_equal(rc.mask > 0.5, rp.mask > 0.5)


def test_dressing_covers_its_vocabulary_and_masks_occlude(portrait_bundle):
    b, info, _ = portrait_bundle
    styles, glasses, hats = set(), 0, 0
    masked = []
    for i in range(300):
        s = sample_scene(9, "train", i, model_info=info, style="portrait")
        d = s.dressing
        styles.add(d["hair"]["style"])
        glasses += d["glasses"] is not None
        hats += d["hat"] is not None
        if d["mask"] is not None and not s.occluders and len(masked) < 2:
            masked.append(s)
    assert styles == set(HAIR_STYLES)
    assert 30 < glasses < 110 and 10 < hats < 60
    assert masked
    for s in masked:  # a face mask hides the nose, mouth and chin: occluded by construction
        res = compose(s, b, 160, 160, 1)
        if s.attributes["pose"] != "atypical":
            assert res.occlusion_fraction >= OCCLUSION_THRESHOLD, res.occlusion_fraction
            assert res.attributes["occlusions"] is True


def test_portrait_dataset_is_valid_and_deterministic(tmp_path):
    from dad3dheads.synth import synthesize

    def digest(root):
        h = hashlib.sha256()
        for p in sorted((root / "DAD-3DHeadsDataset").rglob("*")):
            if p.is_file():
                h.update(p.read_bytes())
        return h.hexdigest()

    a, b = tmp_path / "a", tmp_path / "b"
    synthesize(a, {"train": 4}, CFG, workers=1, progress=False)
    synthesize(b, {"train": 4}, CFG, workers=2, progress=False)
    assert digest(a) == digest(b)
    problems, counts = check_dataset(a)
    assert problems == [] and counts == {"train": 4}


def test_unknown_style_is_an_error(portrait_bundle):
    _, info, _ = portrait_bundle
    with pytest.raises(ValueError, match="style must be one of"):
        sample_scene(1, "train", 0, model_info=info, style="cartoon")
