"""PNG checks of the tests that render figures (shtools render, its command line)."""

from pathlib import Path

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def read_png(path):
    """The RGB pixels (H, W, 3) uint8 of the PNG at ``path``, after checking its signature and
    that PIL reads it as an intact PNG."""
    from PIL import Image

    data = Path(path).read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} does not start with the PNG signature"
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        assert image.format == "PNG"
        return np.asarray(image.convert("RGB"))
