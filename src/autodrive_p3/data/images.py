"""Reading camera images and writing model-input frames (JPEG), with errors that name the file.

Example:
    >>> import tempfile, pathlib
    >>> from PIL import Image
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> Image.new("RGB", (160, 90), (10, 20, 30)).save(d / "a.jpg")
    >>> save_frame(load_image(d / "a.jpg").resize((16, 9)), d / "out" / "b.jpg", 90)
    >>> Image.open(d / "out" / "b.jpg").size
    (16, 9)
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image, UnidentifiedImageError

from autodrive_p3.atomic import atomic_path


class ImageError(ValueError):
    """A camera image is missing or unreadable; the message names the file."""


def load_image(path: str | Path, draft: tuple[int, int] | None = None) -> Image.Image:
    """An RGB image, fully decoded (so a truncated file fails here, naming it).

    ``draft`` = (W, H) lets the JPEG decoder scale by 1/2, 1/4 or 1/8 while decoding, to the smallest size still
    >= (W, H): 3-4x faster for frames that are downsized anyway.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: image file not found")
    try:
        with Image.open(path) as im:
            if draft is not None:
                im.draft("RGB", draft)
            return im.convert("RGB")
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise ImageError(f"{path}: not a readable image ({e})") from e


def save_frame(image: Image.Image, path: str | Path, quality: int) -> None:
    """Write a JPEG atomically (temp file + rename), creating the folder."""
    with atomic_path(path) as tmp:
        image.save(tmp, format="JPEG", quality=quality)


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the working directory (the repo root for stages) when inside it, else absolute."""
    p = Path(path).absolute()
    try:
        return p.relative_to(Path.cwd()).as_posix()
    except ValueError:
        return p.as_posix()
