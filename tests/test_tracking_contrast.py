"""Low-contrast overhead video: grey levels are stretched before detection, so a washed-out
session tracks through the video (luma) path as well as from images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from labeltools.tracking.aruco import STRETCH_BELOW_LEVELS, stretch_contrast
from labeltools.tracking.evaluation import evaluate
from labeltools.tracking.track import track_video
from tests.factories.sessions import make_session


def test_normal_contrast_is_left_alone() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (60, 80), dtype=np.uint8)
    assert stretch_contrast(cv2, img) is img


def test_low_contrast_is_stretched_affinely() -> None:
    rng = np.random.default_rng(1)
    img = (100 + rng.integers(0, 30, (60, 80))).astype(np.uint8)
    out = stretch_contrast(cv2, img)
    assert out is not img and out.dtype == np.uint8
    lo, hi = int(out.min()), int(out.max())
    assert hi - lo >= STRETCH_BELOW_LEVELS
    # Order of grey levels kept (affine, increasing): no edge moves.
    order = np.argsort(img.ravel(), kind="stable")
    assert np.all(np.diff(out.ravel()[order].astype(int)) >= 0)


def test_flat_image_is_returned_as_it_is() -> None:
    img = np.full((20, 20), 77, dtype=np.uint8)
    assert stretch_contrast(cv2, img) is img


@pytest.mark.slow
def test_a_washed_out_video_tracks_almost_every_frame(tmp_path: Path) -> None:
    s = make_session(tmp_path, n_frames=60, width=960, height=540, occlude=False)
    cap = cv2.VideoCapture(str(s.video))
    fps = cap.get(cv2.CAP_PROP_FPS)
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    h, w = frames[0].shape[:2]
    low = tmp_path / "low.mp4"
    vw = cv2.VideoWriter(str(low), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:  # contrast x0.1 around mid-grey
        vw.write(np.clip(128 + (f.astype(np.float32) - 128) * 0.1, 0, 255).astype(np.uint8))
    vw.release()
    poses, rep = track_video(low, s.arena_file, camera=s.camera_file, times=s.times)
    assert rep.tracked_fraction >= 0.97
    err = evaluate(poses, pd.read_parquet(s.truth))
    assert err["pos_err_median"] < 2.0  # mm
