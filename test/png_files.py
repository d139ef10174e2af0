"""A check that a file written as a figure is a PNG image."""

import os

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def is_png(path: str | os.PathLike) -> bool:
    """Return whether ``path`` starts with the PNG signature."""
    with open(path, 'rb') as stream:
        return stream.read(len(PNG_SIGNATURE)) == PNG_SIGNATURE
