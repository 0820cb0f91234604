"""Frames for the camera tests: noise grabs and small synthetic videos (seeded)."""

import cv2
import numpy as np

from spg.devices.protocols import Frame


def noise_frames(n, cams=("cam1", "cam2"), shape=(48, 64), seed=0):
    rng = np.random.default_rng(seed)
    return [
        tuple(Frame(c, k, 0.04 * k, rng.integers(0, 255, shape, dtype=np.uint8)) for c in cams)
        for k in range(n)
    ]


def write_video(path, frames, fps=25.0):
    h, w = frames[0].shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), False)
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()


def video_frames(n, freeze_at=None, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        if freeze_at is not None and k == freeze_at:
            out.append(out[-1].copy())
            continue
        img = rng.integers(10, 40, (96, 128), dtype=np.uint8)
        cv2.circle(img, (20 + 5 * k, 48), 4, 220, -1)
        out.append(img)
    return out
