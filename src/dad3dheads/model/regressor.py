"""The whole network, end to end: DAD-3DNet, the head-model decoder and the camera.

:class:`HeadRegressor` is what training and inference share: the encoder /
BiFPN / heads network (:class:`~dad3dheads.model.dad3dnet.DAD3DNet`), the
head-model layer that turns its parameters into a mesh, the 68-landmark
embedding, and the conversion of the network's rotation into the camera frame
for a view-frame model (``model.rotation_frame: view``, :mod:`dad3dheads.geometry.view`).
One forward pass of a batch of crops is :meth:`HeadRegressor.run`, decoded into a
:class:`Pass` in the crop's own frame; test-time augmentation
(:mod:`dad3dheads.inference.tta`) transforms the crops, runs passes and averages
them, and training (:mod:`dad3dheads.train.module`) computes its losses on them.
A pass's mesh is posed and projected by :func:`pose_to_crop`
(:func:`~dad3dheads.headmodel.posing.pose_vertices` then the weak-perspective camera),
defined beside :func:`~dad3dheads.model.dad3dnet.decode`, which uses it too.

A batch of crops is placed in its images by a :class:`~dad3dheads.geometry.crop.CropBatch`;
the methods that take one also take a dataset batch's packed ``(B, 5)`` ``crop``
tensor, converted on the way in (:meth:`~dad3dheads.geometry.crop.CropBatch.of`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..errors import InputError
from ..geometry.crop import CropBatch, CropTransform
from ..geometry.rotations import rotation_6d_to_matrix
from ..geometry.view import to_camera_frame
from ..headmodel import HeadAssets, HeadModelData, HeadModelLayer, coefficient_bounds
from ..headmodel.symmetry import mirror_maps
from .config import ModelConfig
from .dad3dnet import DAD3DNet, DAD3DNetOutput, decode, pose_to_crop
from .spec import HeadParams, ParameterSpec

__all__ = ["HeadRegressor", "Pass", "pose_to_crop"]

log = logging.getLogger(__name__)


@dataclass
class Pass:
    """One network pass over a batch of crops, decoded, in the crop's frame.

    Attributes:
        out: the network's raw output (heatmaps, landmarks, parameter vectors).
        params: its parameter vectors unpacked.
        vertices: ``(B, V, 3)`` model space (shape, expression and jaw only).
        rotation: ``(B, 3, 3)`` in the network's frame (camera, or the viewing ray's).
        translation: ``(B, 2)`` the weak-perspective translation (crop units, [-1, 1]).
        factor: ``(B, 1)`` the weak-perspective factor ``1 + s``.
        landmarks: ``(B, 68, 2)`` the landmark head's points, crop pixels.
        log_focal: ``(B, 1)`` the focal head's output (crop units), or ``None``.
        anchor: ``(B, 2)`` where the viewing ray meets the crop (translation units): the
            translation.
    """

    out: DAD3DNetOutput
    params: HeadParams
    vertices: Tensor
    rotation: Tensor
    translation: Tensor
    factor: Tensor
    landmarks: Tensor
    log_focal: Tensor | None
    anchor: Tensor


class HeadRegressor(nn.Module):
    """DAD-3DNet with its head-model decoder and camera: crops in, heads out.

    Built from a :class:`~dad3dheads.model.config.ModelConfig`, the head model's
    data and its topology assets; ``pretrained_state`` (encoder weights) only
    when training starts from them.
    """

    # buffers (registered in __init__)
    head_idx: Tensor
    lmk_idx: Tensor
    lmk_w: Tensor

    def __init__(
        self,
        cfg: ModelConfig,
        data: HeadModelData,
        assets: HeadAssets,
        pretrained_state: dict[str, Tensor] | None = None,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.image_size = cfg.image_size
        self.head_model_name = data.name
        self.head_model_hash = str(data.metadata.get("content_sha256", ""))
        self.layer = HeadModelLayer(
            data, num_shape=cfg.num_shape, num_expression=cfg.num_expression
        )
        self.spec = ParameterSpec.for_head_model(self.layer.num_shape, self.layer.num_expression)
        self.view_frame = cfg.rotation_frame == "view"
        self.net = DAD3DNet(
            self.spec,
            cfg.encoder,
            feature_size=cfg.feature_size,
            bifpn_blocks=cfg.bifpn_blocks,
            pretrained_state=pretrained_state,
            predict_focal=self.view_frame,
            heatmap_prior=cfg.heatmap_prior,
            head_dropout=cfg.head_dropout,
            pool_grid=cfg.pool_grid,
            rotation_head=cfg.rotation_head,
        ).to(memory_format=torch.channels_last)
        if cfg.bound_coefficients:
            bounds = coefficient_bounds(data, self.layer.num_shape, self.layer.num_expression)
            self.net.set_coefficient_bounds(*(torch.as_tensor(b) for b in bounds.as_vectors()))
        self.register_buffer(
            "head_idx", torch.as_tensor(assets.vertex_set("head")), persistent=False
        )
        idx, w = assets.landmarks_68.vertex_weights(assets.faces)
        self.register_buffer("lmk_idx", torch.as_tensor(idx), persistent=False)
        self.register_buffer("lmk_w", torch.as_tensor(w, dtype=torch.float32), persistent=False)
        self.assets = assets
        self.faces = assets.faces
        self._flip_maps: tuple[Tensor, Tensor] | bool | None = None
        # the checkpoint's label and experiment config (model/checkpoint.py load_model)
        self.label = ""
        self.config: dict[str, Any] | None = None

    def forward(self, images: Tensor) -> DAD3DNetOutput:
        """The network's raw output for ImageNet-normalised crops ``(B, 3, S, S)``."""
        return self.net(images)

    def run(self, images: Tensor) -> Pass:
        """One pass over crops ``(B, 3, S, S)`` of any size ``S``, decoded (:class:`Pass`)."""
        S = images.shape[-1]
        out = self.net(images.contiguous(memory_format=torch.channels_last))
        v, _, p = decode(out.params, self.spec, self.layer, S)
        t = p.translation[:, :2]
        return Pass(
            out=out,
            params=p,
            vertices=v,
            rotation=rotation_6d_to_matrix(p.rotation),
            translation=t,
            factor=1.0 + p.scale,
            landmarks=out.landmarks * S,
            log_focal=out.log_focal,
            anchor=t,
        )

    def landmarks68(self, points: Tensor) -> Tensor:
        """68 landmarks of ``(B, V, D)`` points (barycentric, any coordinates)."""
        return (points[:, self.lmk_idx] * self.lmk_w[None, :, :, None]).sum(2)

    def face_frame(self) -> np.ndarray:
        """The head model's face frame ``A`` ``(3, 3)`` (:mod:`dad3dheads.headmodel.frame`,
        from the template's 68 landmarks): a rotation ``R`` in the model's axes is the
        reported pose ``R A^T``."""
        from ..headmodel.frame import face_frame

        template = self.layer.v_template.T.double()[None]
        return face_frame(self.landmarks68(template)[0].cpu().numpy())

    def crop_to_image(self, crop_points: Tensor, transform: CropTransform) -> tuple[Tensor, Tensor]:
        """One head's ``(V, 3)`` crop-pixel points -> image pixels, and its 68 landmarks."""
        pts = transform.invert(crop_points.double())
        return pts, self.landmarks68(pts[None].float())[0].double()

    def warn_if_focal_unused(self, focal: float | None) -> None:
        """A focal length given to a camera-frame model has no effect: say so."""
        if focal is not None and not self.view_frame:
            log.warning(
                "a camera-frame model (model.rotation_frame=camera): focal_length is unused"
            )

    def anchor_to_image(self, anchor: Tensor, crop: CropBatch | Tensor) -> Tensor:
        """Image pixels ``(B, 2)`` (float64) of an anchor in the translation's units
        (the crop pixel ``(t + 1) / 2 * S``, mapped back by the crops' transforms
        ``crop``, or their packed ``(B, 5)`` tensor)."""
        c = CropBatch.of(crop).to(dtype=torch.float64)
        pixel = (anchor[:, :2].to(c.origin) + 1.0) / 2.0 * self.image_size
        return c.invert(pixel[:, None])[:, 0]

    def camera_rotation(
        self,
        rotation: Tensor,
        anchor: Tensor,
        log_focal: Tensor | None,
        crop: CropBatch | Tensor,
        image_size: Tensor,
        focal: float | None = None,
    ) -> tuple[Tensor, Tensor | None]:
        """Camera-frame rotations ``(B, 3, 3)`` (what the benchmark scores) and the focal
        lengths ``(B,)`` used, in image pixels (``None`` for a camera-frame model).

        With ``model.rotation_frame=camera`` the network's ``rotation`` is returned
        as it is. With ``view`` it is ``R_ray @ R_view`` (:mod:`dad3dheads.geometry.view`):
        the ray through the head's ``anchor`` (translation units, mapped to the image by
        ``crop``, a :class:`~dad3dheads.geometry.crop.CropBatch` or its packed ``(B, 5)``
        tensor), the principal point at the centre of ``image_size`` ``(B, 2)`` (W, H),
        and the focal length ``focal`` (a known camera) or else the network's estimate
        ``exp(log_focal) * S / crop_scale``.
        """
        if not self.view_frame:
            return rotation, None
        dt, dev = torch.float64, rotation.device
        c, size = CropBatch.of(crop).to(dev, dt), image_size.to(dev, dt)
        point = self.anchor_to_image(anchor, c)
        if focal is not None:
            f = torch.full((rotation.shape[0],), float(focal), dtype=dt, device=dev)
        elif log_focal is not None:
            f = torch.exp(log_focal[:, 0].to(dt)) * self.image_size / c.scale
        else:
            raise InputError("a view-frame model needs a focal length or its focal head")
        K = torch.stack((f, f, size[:, 0] / 2, size[:, 1] / 2), dim=-1)
        return to_camera_frame(rotation.to(dt), point, K).to(rotation.dtype), f

    def flip_maps(self) -> tuple[Tensor, Tensor] | None:
        """The head model's left/right vertex map and 68-landmark map, for flip averaging.

        ``None`` (with a warning, once) when the template is not left/right symmetric
        to within 1 mm: flip averaging then falls back to one pass.
        """
        if self._flip_maps is None:
            template = self.layer.v_template.T.double().cpu().numpy()
            try:
                self._flip_maps = mirror_maps(template, self.assets)
            except ValueError as exc:
                log.warning(
                    "%s head model: %s; flip averaging is off (one pass)", self.head_model_name, exc
                )
                self._flip_maps = False
        return self._flip_maps if isinstance(self._flip_maps, tuple) else None

    def describe(self) -> dict[str, Any]:
        """What a checkpoint records of this network (:mod:`dad3dheads.model.checkpoint`)."""
        return {
            "head_model": self.head_model_name,
            "head_model_sha256": self.head_model_hash,
            "spec": [list(f) for f in self.spec.fields],
        }
