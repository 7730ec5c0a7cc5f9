"""PNG figures read back as pixels, and what makes a figure not blank."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.image import imread


def png_pixels(data: bytes) -> np.ndarray:
    return imread(io.BytesIO(data), format="png")


def assert_not_blank(pixels: np.ndarray) -> None:
    rgb = pixels[..., :3].reshape(-1, 3)
    assert float(rgb.std(axis=0).max()) > 0.05
    assert np.unique(np.round(rgb * 255).astype(int), axis=0).shape[0] > 50
