"""Camera images as numpy arrays and PIL images: validation, centre crop and resize.

No torch here: the ONNX Runtime navigator (:mod:`lwmnav.deploy.runtime`) prepares a robot's
camera frames with the same functions that prepare the training frames
(:func:`lwmnav.data.loader.fit_image`), so both give the same pixels.
"""

from __future__ import annotations

import numpy as np


def check_image(image: np.ndarray, what: str = "image") -> np.ndarray:
    """A camera image must be uint8 [H, W, 3]."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{what} must be uint8 [H, W, 3]; got {image.dtype} {list(image.shape)}")
    return image


def crop_and_resize(im, size: tuple[int, int] | None, crop_aspect: float | None = None):
    """An RGB PIL image centre-cropped to ``crop_aspect`` (width / height; None: no crop), then
    resized bilinearly to ``size`` (width, height; None: kept). The one implementation, for
    training frames and for the converters writing them."""
    from PIL import Image

    if crop_aspect is not None:
        iw, ih = im.size
        if iw / ih > crop_aspect:
            cw = int(round(ih * crop_aspect))
            left = (iw - cw) // 2
            im = im.crop((left, 0, left + cw, ih))
        elif iw / ih < crop_aspect:
            ch = int(round(iw / crop_aspect))
            top = (ih - ch) // 2
            im = im.crop((0, top, iw, top + ch))
    if size is not None and im.size != tuple(size):
        im = im.resize(tuple(size), Image.BILINEAR)
    return im
