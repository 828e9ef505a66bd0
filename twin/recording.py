"""Writes videos (WebM, MP4 or GIF) and PNG frames; each file appears complete or not at all.

WebM holds VP9, which every browser plays (the reports link to it); MP4 holds MPEG-4 Part 2, the only MP4
codec OpenCV's wheel writes, which plays in VLC and ffplay but not in browsers; GIF plays everywhere."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from scenes.atomic import atomic_path, temp_path

CODECS = {".webm": "VP90", ".mp4": "mp4v"}
"""The OpenCV codec per file type (GIF goes through Pillow)."""
VIDEO_FORMATS = ("webm", "mp4", "gif")
"""What VideoWriter writes, the browser-playable one first."""


class VideoWriter:
    """Collects RGB frames and writes a WebM (VP9) or MP4 (OpenCV) or a GIF (Pillow) on close, atomically."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps = Path(path), fps
        if self.path.suffix.lower().lstrip(".") not in VIDEO_FORMATS:
            raise ValueError(f"{self.path}: video must end in " + ", ".join(f".{f}" for f in VIDEO_FORMATS))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = temp_path(self.path)  # written as frames come, renamed over the path on close
        self._frames: list[np.ndarray] = []
        self._mp4 = None

    def add(self, rgb: np.ndarray) -> None:
        """Appends one RGB frame."""
        if self.path.suffix.lower() == ".gif":
            self._frames.append(rgb)
            return
        if self._mp4 is None:
            h, w = rgb.shape[:2]
            codec = CODECS[self.path.suffix.lower()]
            self._mp4 = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*codec), self.fps, (w, h))
            if not self._mp4.isOpened():
                raise RuntimeError(f"{self.path}: OpenCV cannot write {codec} here; use a .gif path instead")
        self._mp4.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

    def close(self) -> Path:
        """Finishes the file and renames it into place; returns its path."""
        if self._mp4 is not None:
            self._mp4.release()
        elif self._frames:
            images = [Image.fromarray(f) for f in self._frames]
            images[0].save(self._tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(1000 / self.fps), loop=0, optimize=False)
        else:
            return self.path
        self._tmp.replace(self.path)
        return self.path


def write_png(path: Path, image: np.ndarray) -> None:
    """RGB uint8 or single-channel uint16 (e.g. depth in millimetres) PNG, written atomically."""
    data = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), data):
            raise OSError(f"{path}: could not write PNG")
