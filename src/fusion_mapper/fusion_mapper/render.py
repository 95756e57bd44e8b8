"""Maps as greyscale PNG images (white free, black occupied, north up)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


def map_image(prob_map: np.ndarray, scale: int = 3) -> Image.Image:
    """A greyscale image of a map in [0, 1]: 0 -> white, 1 -> black; row 0 at the bottom."""
    pixels = np.rint((1.0 - np.clip(prob_map, 0.0, 1.0)) * 255.0).astype(np.uint8)[::-1]
    img = Image.fromarray(pixels, mode='L')
    return img.resize((img.width * scale, img.height * scale), Image.Resampling.NEAREST) if scale > 1 else img


def save_png(prob_map: np.ndarray, path: str | Path, scale: int = 3) -> Path:
    """Write a map as PNG; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    map_image(prob_map, scale).save(path)
    return path
