"""Cuts the object's points out of the camera's world-frame point cloud."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem

from usn_drake.geometry.clouds import crop_to_object


class ObjectCloudSegmenter(LeafSystem):
    """Input ``cloud`` (PointCloud, world frame) -> output ``object_cloud``.

    Keeps the points inside a world-frame workspace box and above the table top.
    """

    def __init__(self, box_min, box_max, table_z: float, table_margin: float):
        super().__init__()
        self._box_min = np.asarray(box_min, dtype=float)
        self._box_max = np.asarray(box_max, dtype=float)
        self._table_z = float(table_z)
        self._margin = float(table_margin)
        self.DeclareAbstractInputPort("cloud", AbstractValue.Make(PointCloud()))
        self.DeclareAbstractOutputPort("object_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)

    def _calc(self, context, output) -> None:
        cloud = self.get_input_port(0).Eval(context)
        pts = crop_to_object(cloud.xyzs().T, self._box_min, self._box_max, self._table_z, self._margin)
        out = PointCloud(len(pts), Fields(BaseField.kXYZs))
        out.mutable_xyzs()[:] = pts.T
        output.set_value(out)


class ImageSizeMismatch(RuntimeError):
    """An image that came in is not the size of the scenario's camera (a user's setup error)."""


class ImageSizeCheck(LeafSystem):
    """Input ``image`` -> output ``image``, the same, once its size is the camera's.

    On hardware the images come over LCM from whatever camera is there; a size other than the
    scenario's would be turned into a cloud with the wrong intrinsics, silently."""

    def __init__(self, image_type: type, width: int, height: int, what: str):
        super().__init__()
        self._size, self._what = (int(width), int(height)), what
        self._image = self.DeclareAbstractInputPort("image", AbstractValue.Make(image_type()))
        self.DeclareAbstractOutputPort("image", lambda: AbstractValue.Make(image_type()), self._calc)

    def _calc(self, context, output) -> None:
        image = self._image.Eval(context)
        size = (image.width(), image.height())
        if size == (0, 0):
            raise ImageSizeMismatch(f"{self._what}: the message holds no image of this kind (0 x 0 pixels); the "
                                    f"scenario's camera is {self._size[0]} x {self._size[1]} (width x height)")
        if size != self._size:
            raise ImageSizeMismatch(f"{self._what}: the image is {size[0]} x {size[1]} pixels, the scenario's "
                                    f"camera {self._size[0]} x {self._size[1]} (width x height)")
        output.set_value(image)
