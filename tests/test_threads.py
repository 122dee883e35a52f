"""labeltools._threads: the cores shared between FFmpeg's, OpenCV's and labeltools' threads."""

from __future__ import annotations

import os

import cv2
import pytest

from labeltools._threads import decode_split, opencv_threads, threads_per_worker


@pytest.fixture(autouse=True)
def _restore_opencv_threads() -> object:
    before = cv2.getNumThreads()
    yield None
    cv2.setNumThreads(before)


@pytest.mark.parametrize(("n", "want"), [(1, (1, 1)), (2, (1, 1)), (3, (1, 2)), (8, (4, 4))])
def test_decode_split_halves_opencvs_threads(n: int, want: tuple[int, int]) -> None:
    cv2.setNumThreads(n)
    assert decode_split() == want


def test_workers_share_the_cores() -> None:
    cores = os.cpu_count() or 1
    assert threads_per_worker(1) == cores
    assert threads_per_worker(0) == cores
    assert threads_per_worker(cores + 1) == 1


def test_opencv_threads_are_restored_after_an_error() -> None:
    cv2.setNumThreads(2)
    with pytest.raises(RuntimeError), opencv_threads(1):
        assert cv2.getNumThreads() == 1
        raise RuntimeError("inside")
    assert cv2.getNumThreads() == 2
