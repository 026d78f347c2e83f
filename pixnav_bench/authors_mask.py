"""The goal mask as the authors' network saw it (``--protocol authors``), rebuilt from ours.

Upstream (wzcai99/Pixel-Navigator ``evaluate_policy.py`` lines 53-58) draws a 10 x 10 window at
rows r-5 .. r+4 and columns c-5 .. c+4 of the goal pixel on its 480 x 640 sensor (``config_utils.py``
``image_height=480, image_width=640``), clipped at the border, as 0/255; ``policy_agent.py`` then
resizes it to 224 x 224 with OpenCV's default bilinear filter and divides by 255. Ours is an 8 x 8
window at 120 x 160: about ten times the authors' share of the frame (1/300 against 1/3072).

10/480 of our 120 rows is 2.5 rows, which our frame cannot draw, so the mask is drawn on the
authors' sensor instead and resized as they resize it. The rounding: our goal pixel (r, c) of an
H0 x W0 frame is the sensor pixel (floor((r + 0.5) * 480 / H0), floor((c + 0.5) * 640 / W0)); at
120 x 160 that is (4r + 2, 4c + 2), so the window's rows 4r - 3 .. 4r + 6 are centred on the centre of
our pixel (4r + 1.5) as upstream's are on theirs. The goal pixel is read back from our 8 x 8 mask
(``pixnav_data.episodes.goal_mask``), the only input an agent has.
"""

from __future__ import annotations

import numpy as np

from .errors import BenchConfigError

#: config_utils.py: ``image_height=480, image_width=640`` (H x W of the authors' sensor)
AUTHORS_SENSOR = (480, 640)
#: evaluate_policy.py: ``target_mask[target_z-5:target_z+5, target_x-5:target_x+5] = 255``
AUTHORS_MASK_BEFORE, AUTHORS_MASK_AFTER = 5, 5


def goal_pixel_of_mask(mask: np.ndarray) -> tuple[int, int] | None:
    """(r, c) of our 8 x 8 goal mask (H0, W0) 0/1 (rows r-4 .. r+3, clipped), None for an empty mask;
    BenchConfigError for a mask that is not such a window."""
    from pixnav_data.episodes import MASK_HALF, goal_mask

    mask = np.asarray(mask)
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return None
    top, left = int(rows.min()), int(cols.min())
    r = top + MASK_HALF if top > 0 else int(rows.max()) - (MASK_HALF - 1)
    c = left + MASK_HALF if left > 0 else int(cols.max()) - (MASK_HALF - 1)
    if not np.array_equal(mask != 0, goal_mask(r, c, *mask.shape) != 0):
        raise BenchConfigError("--protocol", f"the authors' mask is rebuilt from an 8 x 8 goal mask; this one "
                                             f"({len(rows)} pixels in rows {top}-{rows.max()}) is not one")
    return r, c


def sensor_pixel(r: int, c: int, height: int, width: int) -> tuple[int, int]:
    """Our pixel (r, c) of a height x width frame as a pixel of the authors' 480 x 640 sensor (module doc)."""
    H, W = AUTHORS_SENSOR
    return int((r + 0.5) * H / height), int((c + 0.5) * W / width)


def authors_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(h, w) float32 in [0, 1]: the authors' 10 x 10 window at 480 x 640 for our mask (H0, W0),
    resized bilinearly to ``size`` = (h, w) and divided by 255, as policy_agent.py does."""
    import cv2

    H, W = AUTHORS_SENSOR
    m = np.zeros((H, W), np.uint8)
    pixel = goal_pixel_of_mask(mask)
    if pixel is not None:
        ra, ca = sensor_pixel(*pixel, *np.asarray(mask).shape)
        m[max(ra - AUTHORS_MASK_BEFORE, 0):min(ra + AUTHORS_MASK_AFTER, H),
          max(ca - AUTHORS_MASK_BEFORE, 0):min(ca + AUTHORS_MASK_AFTER, W)] = 255
    return cv2.resize(m, (size[1], size[0])).astype(np.float32) / 255.0
