"""Camera calibration from views of a ChArUco board or a chessboard.

A calibration runs in four steps, each usable alone:

1. :func:`parse_board` reads the board spec (``charuco:7x5:40:30:DICT_5X5_100``: 7 x 5
   squares of 40 mm with 30 mm markers; ``chessboard:9x6:25``: 9 x 6 inner corners of
   25 mm squares).
2. :class:`BoardDetector` finds the board's corners in a grey image (ChArUco corners by
   ``cv2.aruco.CharucoDetector``, chessboard corners by ``cv2.findChessboardCornersSB``).
3. :func:`select_views` keeps the sharp views (variance of the Laplacian) that differ
   most in where the board is, how large and how tilted (farthest-point selection,
   deterministic).
4. :func:`calibrate_views` runs ``cv2.calibrateCamera`` (plumb_bob: k1, k2, p1, p2, k3),
   with the RMS and per-view reprojection errors and a coverage grid of the image cells
   where a corner was seen; :func:`check_calibration` refuses poor coverage and warns on a
   high RMS or outlier views.

:func:`calibrate` does all four from a video or a folder of images and writes the OpenCV
FileStorage camera file that ``aruco-track --camera`` reads (:func:`labeltools.arena.
load_camera`). :func:`board_sheet` / :func:`write_board_sheet` draw the board at exact
size for printing (with the writers of :mod:`labeltools.rig.markers`). OpenCV is imported
only inside the functions.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Unpack

import numpy as np

from labeltools._records import resolved
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike, UInt8Array
from labeltools.arena import CameraSpec
from labeltools.errors import InputError, ParameterError
from labeltools.rig.board import (
    BoardSheet,
    BoardSheetReport,
    BoardSpec,
    board_image,
    board_sheet,
    parse_board,
    write_board_sheet,
)
from labeltools.rig.options import MIN_VIEWS, CalibrateOptions, CalibrateParams

__all__ = [
    "CAMERA_SUFFIXES",
    "MIN_VIEWS",
    "BoardDetector",
    "BoardSheet",
    "BoardSheetReport",
    "BoardSpec",
    "CalibrateOptions",
    "Calibration",
    "CalibrationReport",
    "Detection",
    "Scan",
    "board_image",
    "board_sheet",
    "calibrate",
    "calibrate_views",
    "camera_file_text",
    "check_calibration",
    "check_camera_output",
    "coverage_grid",
    "coverage_image",
    "parse_board",
    "scan_frames",
    "select_views",
    "sharpness",
    "write_board_sheet",
    "write_camera_file",
]

log = logging.getLogger(__name__)


#: OpenCV FileStorage picks the format from the file name's suffix.
CAMERA_SUFFIXES = (".yaml", ".yml", ".xml", ".json")
#: What a camera file written here says it is (how ``overwrite`` recognises one).
GENERATOR = "labeltools calibrate"
COVERAGE_CELLS = (8, 6)
"""Coverage grid (columns, rows) over the image."""
MAX_CANDIDATES = 300
"""Frames of a video looked at (evenly spaced): more only repeat neighbouring views."""


# ----------------------------------------------------------------------------- detection


@dataclass(frozen=True)
class Detection:
    """The board's corners found in one image."""

    ids: IntArray
    """(n,) corner ids (row by row over the board's inner corners)."""
    image_points: FloatArray
    """(n, 2) pixel coordinates (OpenCV's: the centre of the top-left pixel is 0, 0)."""
    object_points: FloatArray
    """(n, 3) board coordinates in mm."""

    def __len__(self) -> int:
        return int(self.ids.size)


#: Fewest corners a view must show (and not all on one line) to be used.
MIN_CORNERS = 6


def _spans_plane(obj: FloatArray, square: float) -> bool:
    """Whether the corners span the board plane (not all on one line)."""
    if len(obj) < MIN_CORNERS:
        return False
    centred = obj[:, :2] - obj[:, :2].mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return bool(s[-1] > 0.5 * square)


class BoardDetector:
    """Finds ``board``'s corners in grey images: ``detector(image) -> Detection | None``."""

    def __init__(self, board: BoardSpec) -> None:
        import cv2

        self.board = board
        self._points = board.object_points()
        self._detector: Any = None
        if board.kind == "charuco":
            self._detector = cv2.aruco.CharucoDetector(board.cv2_board())

    def __call__(self, image: UInt8Array) -> Detection | None:
        import cv2

        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if self.board.kind == "charuco":
            corners, ids, _, _ = self._detector.detectBoard(grey)
            if corners is None or ids is None or len(ids) < MIN_CORNERS:
                return None
            idx = np.asarray(ids, dtype=np.int64).ravel()
            uv = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
        else:
            flags = cv2.CALIB_CB_NORMALIZE_IMAGE
            found, corners = cv2.findChessboardCornersSB(grey, self.board.corner_grid, flags=flags)
            if not found or corners is None:
                return None
            uv = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
            idx = np.arange(len(uv), dtype=np.int64)
        obj = self._points[idx]
        if not _spans_plane(obj, self.board.square_mm):
            return None
        return Detection(idx, uv, obj)


def sharpness(image: UInt8Array) -> float:
    """Variance of the Laplacian of the grey image: low when it is blurred."""
    import cv2

    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return float(cv2.Laplacian(grey, cv2.CV_64F).var())


# ----------------------------------------------------------------------------- scanning


@dataclass(frozen=True)
class Scan:
    """What a pass over the frames found: one entry per frame looked at."""

    names: tuple[str, ...]
    """Image file names, or ``frame N`` for a video."""
    detections: tuple[Detection | None, ...]
    sharpness: FloatArray
    image_size: tuple[int, int]
    """(width, height) in pixels."""
    n_frames: int
    """Frames read (a video's frames between those looked at included)."""


def _iter_source(p: Path, *, stride: int) -> Iterator[tuple[str, UInt8Array | None]]:
    """``(name, image)`` of a folder's images or every frame of a video (``None`` for the
    frames between every ``stride``-th, which are only counted)."""
    import cv2

    from labeltools.tracking.frames import image_files, iter_frames, read_checked

    if p.is_dir():
        files = image_files(p)
        if not files:
            raise InputError(
                f"{p} holds no images (.png, .jpg, ...); pass a folder of photos of the board "
                "or a video of it"
            )
        for f in files:
            img = read_checked(f, cv2.IMREAD_GRAYSCALE, f"image {f}")
            yield f.name, np.asarray(img, dtype=np.uint8)
        return
    for i, _, frame in iter_frames(p, grey=True):
        yield f"frame {i}", (np.asarray(frame, dtype=np.uint8) if i % stride == 0 else None)


def scan_frames(
    source: PathLike,
    board: BoardSpec,
    *,
    progress: Callable[[int], None] | None = None,
) -> Scan:
    """Detect ``board`` in a folder of images or a video (at most MAX_CANDIDATES frames of
    a video, evenly spaced, are looked at).

    Raises:
        InputError: the source does not exist, holds no images, an image is unreadable,
            the video cannot be read, or the images differ in size.
    """
    import cv2

    from labeltools.tracking.frames import frame_count_hint

    p = Path(source)
    if not p.exists():
        raise InputError(
            f"{p} does not exist; pass a folder of photos of the board or a video of it"
        )
    n_hint = None if p.is_dir() else frame_count_hint(p)
    stride = max(1, math.ceil(n_hint / MAX_CANDIDATES)) if n_hint else 1
    detect = BoardDetector(board)
    names: list[str] = []
    found: list[Detection | None] = []
    sharp: list[float] = []
    size: tuple[int, int] | None = None
    n = 0
    for name, img in _iter_source(p, stride=stride):
        n += 1
        if progress is not None:
            progress(1)
        if img is None:
            continue
        grey = img if img.ndim == 2 else np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), np.uint8)
        shape = (int(grey.shape[1]), int(grey.shape[0]))
        if size is None:
            size = shape
        elif shape != size:
            raise InputError(
                f"{name} in {p} is {shape[0]}x{shape[1]} but the first image is "
                f"{size[0]}x{size[1]}; calibrate one camera setting at a time"
            )
        names.append(name)
        found.append(detect(grey))
        sharp.append(sharpness(grey))
    assert size is not None  # _iter_source raises on an empty source
    return Scan(tuple(names), tuple(found), np.asarray(sharp, dtype=np.float64), size, n)


# ----------------------------------------------------------------------------- selection


def _descriptor(d: Detection, board: BoardSpec, image_size: tuple[int, int]) -> FloatArray:
    """Where the board is (centre), how large (spread) and how tilted (plane normal), each
    scaled to about 0..1."""
    import cv2

    w, h = image_size
    uv = d.image_points
    centre = uv.mean(axis=0) / np.array([w, h])
    spread = math.sqrt(float(np.prod(uv.max(axis=0) - uv.min(axis=0)))) / math.hypot(w, h)
    hom, _ = cv2.findHomography(d.object_points[:, :2], uv)
    normal = np.zeros(2)
    if hom is not None:
        # With a nominal pinhole (focal = the image's larger side), K^-1 H's first two
        # columns are the board's axes in the camera frame, up to scale.
        f = float(max(w, h))
        k_inv = np.linalg.inv(np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]]))
        m = k_inv @ hom
        r1 = m[:, 0] / np.linalg.norm(m[:, 0])
        r2 = m[:, 1] / np.linalg.norm(m[:, 1])
        n = np.cross(r1, r2)
        n = n / (np.linalg.norm(n) or 1.0)
        normal = n[:2] * math.copysign(1.0, float(n[2]) or 1.0)
    return np.concatenate([centre, [spread * 2.0], normal])


def select_views(
    scan: Scan,
    board: BoardSpec,
    *,
    max_views: int = CalibrateOptions.max_views,
    blur_ratio: float = 0.5,
) -> IntArray:
    """Indices into ``scan`` of the views to calibrate with (sorted).

    Every view with the board is kept when there are at most ``max_views``. Otherwise
    views sharper than ``blur_ratio`` x the median sharpness are kept, and of those the
    ``max_views`` that differ most (centre, size and tilt of the board): the view with the
    most corners first, then each time the one farthest from all chosen. Deterministic.
    """
    if max_views < MIN_VIEWS:
        raise ParameterError(f"max_views={max_views} must be at least {MIN_VIEWS}")
    have = np.array([i for i, d in enumerate(scan.detections) if d is not None], dtype=np.int64)
    if len(have) <= max_views:
        return have
    sharp = scan.sharpness[have]
    keep = have[sharp >= blur_ratio * float(np.median(sharp))]
    if len(keep) < max_views:  # few sharp ones: take the sharpest
        keep = have[np.argsort(-sharp, kind="stable")[:max_views]]
        return np.sort(keep)
    found = [scan.detections[i] for i in keep]
    feats = np.stack([_descriptor(d, board, scan.image_size) for d in found if d is not None])
    counts = np.array([len(d) if d is not None else 0 for d in found])
    chosen = [int(np.argmax(counts))]
    dist = np.linalg.norm(feats - feats[chosen[0]], axis=1)
    while len(chosen) < max_views:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(feats - feats[nxt], axis=1))
    return np.sort(keep[chosen])


# ----------------------------------------------------------------------------- calibration


def coverage_grid(
    points: Sequence[FloatArray],
    image_size: tuple[int, int],
    *,
    cells: tuple[int, int] = COVERAGE_CELLS,
) -> BoolArray:
    """(rows, cols) grid over the image: True where some view saw a corner."""
    w, h = image_size
    cols, rows = cells
    grid = np.zeros((rows, cols), dtype=np.bool_)
    for uv in points:
        cx = np.clip((uv[:, 0] + 0.5) * cols / w, 0, cols - 1).astype(np.int64)
        cy = np.clip((uv[:, 1] + 0.5) * rows / h, 0, rows - 1).astype(np.int64)
        grid[cy, cx] = True
    return grid


@dataclass(frozen=True)
class Calibration:
    """A calibrated camera and how well the views fit it."""

    camera: CameraSpec
    rms: float
    """Reprojection RMS over all corners of all views, px."""
    per_view_rms: FloatArray
    coverage: BoolArray
    """(rows, cols) cells of the image where a corner was seen."""
    board: BoardSpec
    n_corners: int
    fix_k3: bool = False

    @property
    def coverage_fraction(self) -> float:
        return float(self.coverage.mean())


def calibrate_views(
    detections: Sequence[Detection],
    image_size: tuple[int, int],
    board: BoardSpec,
    *,
    fix_k3: bool = CalibrateOptions.fix_k3,
) -> Calibration:
    """``cv2.calibrateCamera`` on the views (plumb_bob; k3 held at 0 with ``fix_k3``).

    Raises:
        InputError: fewer than MIN_VIEWS views.
    """
    import cv2

    if len(detections) < MIN_VIEWS:
        raise InputError(
            f"the board was found in {len(detections)} view(s); calibration needs at least "
            f"{MIN_VIEWS} (15 to 40 is usual): take more views of the whole board"
        )
    obj = [d.object_points.astype(np.float32) for d in detections]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in detections]
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    # The initial matrix and coefficients are ignored (no CALIB_USE_INTRINSIC_GUESS).
    out = cv2.calibrateCameraExtended(
        obj, img, image_size, np.eye(3), np.zeros(5), flags=flags, criteria=crit
    )
    rms, k, dist, per_view = out[0], out[1], out[2], out[7]
    camera = CameraSpec(
        camera_matrix=np.asarray(k, dtype=np.float64),
        dist_coeffs=np.asarray(dist, dtype=np.float64).ravel()[:5],
        image_width=int(image_size[0]),
        image_height=int(image_size[1]),
    )
    return Calibration(
        camera=camera,
        rms=float(rms),
        per_view_rms=np.asarray(per_view, dtype=np.float64).ravel(),
        coverage=coverage_grid([d.image_points for d in detections], image_size),
        board=board,
        n_corners=sum(len(d) for d in detections),
        fix_k3=fix_k3,
    )


def _cells_seen(grid: BoolArray) -> str:
    """Which part of the image the covered cells are in, in words."""
    rows, cols = grid.shape
    ys, xs = np.nonzero(grid)
    if xs.size == 0:
        return "none"
    horiz = ("left", "centre", "right")
    vert = ("top", "middle", "bottom")
    hx = {horiz[min(2, 3 * int(x) // cols)] for x in xs}
    vy = {vert[min(2, 3 * int(y) // rows)] for y in ys}
    if len(hx) == 3 and len(vy) == 3:
        return "spread over the image"
    return f"only {'/'.join(v for v in vert if v in vy)} {'/'.join(h for h in horiz if h in hx)}"


def check_calibration(
    cal: Calibration,
    names: Sequence[str],
    *,
    min_coverage: float = CalibrateOptions.min_coverage,
    max_rms: float = CalibrateOptions.max_rms,
    force: bool = CalibrateOptions.force,
) -> tuple[str, ...]:
    """Warnings about ``cal`` (``names`` name its views); poor coverage is refused.

    Raises:
        InputError: corners were seen in fewer than ``min_coverage`` of the image's cells
            (unless ``force``, which makes it a warning).
    """
    warnings: list[str] = []
    cols, rows = cal.coverage.shape[1], cal.coverage.shape[0]
    seen = int(cal.coverage.sum())
    if cal.coverage_fraction < min_coverage:
        msg = (
            f"the board's corners were seen in {seen} of the image's {cols * rows} cells "
            f"({cal.coverage_fraction:.0%}, {_cells_seen(cal.coverage)}), below "
            f"min_coverage={min_coverage:g}: the distortion is unknown where no corner was "
            "seen. Take views with the board near every edge and corner of the image"
        )
        if not force:
            raise InputError(f"{msg}, or pass force=True to write the file anyway")
        warnings.append(msg)
    if cal.rms > max_rms:
        warnings.append(
            f"reprojection RMS {cal.rms:.2f} px is above max_rms={max_rms:g}: blurred or "
            "misdetected views, a board that is not flat, or wrong square/marker sides"
        )
    med = float(np.median(cal.per_view_rms))
    bad = [
        i for i, e in enumerate(cal.per_view_rms) if e > max(3.0 * med, 0.5 * max_rms) and e > 0.1
    ]
    if bad:
        listed = ", ".join(f"{names[i]} ({cal.per_view_rms[i]:.2f} px)" for i in bad[:6])
        more = f" and {len(bad) - 6} more" if len(bad) > 6 else ""
        warnings.append(
            f"{len(bad)} view(s) fit much worse than the median {med:.2f} px: {listed}{more}; "
            "remove them (blur, glare or a bent board) and calibrate again"
        )
    return tuple(warnings)


# ----------------------------------------------------------------------------- the file


def camera_file_text(cal: Calibration, *, suffix: str = ".yaml", views: int | None = None) -> str:
    """The camera file as OpenCV FileStorage text (YAML, XML or JSON by ``suffix``).

    Keys: ``image_width``, ``image_height``, ``camera_matrix``, ``distortion_model``
    (plumb_bob), ``distortion_coefficients`` (1 x 5), ``rms``, ``per_view_rms``, ``board``,
    ``views``, ``coverage``, ``coverage_grid`` and ``generator``.
    """
    import cv2

    from labeltools._version import __version__

    fmt = {
        ".xml": cv2.FILE_STORAGE_FORMAT_XML,
        ".json": cv2.FILE_STORAGE_FORMAT_JSON,
    }.get(suffix.lower(), cv2.FILE_STORAGE_FORMAT_YAML)
    fs = cv2.FileStorage("camera" + suffix, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY | fmt)
    cam = cal.camera
    fs.write("image_width", int(cam.image_width or 0))
    fs.write("image_height", int(cam.image_height or 0))
    fs.write("camera_matrix", np.asarray(cam.camera_matrix, dtype=np.float64))
    fs.write("distortion_model", "plumb_bob")
    fs.write(
        "distortion_coefficients", np.asarray(cam.dist_coeffs, dtype=np.float64).reshape(1, -1)
    )
    fs.write("rms", float(cal.rms))
    fs.write("per_view_rms", cal.per_view_rms.reshape(-1, 1))
    fs.write("board", cal.board.text)
    fs.write("views", int(views if views is not None else len(cal.per_view_rms)))
    fs.write("fix_k3", int(cal.fix_k3))
    fs.write("coverage", float(cal.coverage_fraction))
    fs.write("coverage_grid", cal.coverage.astype(np.uint8))
    fs.write("generator", f"{GENERATOR} {__version__}")
    return str(fs.releaseAndGetString())


def _check_suffix(p: Path) -> None:
    if p.suffix.lower() not in CAMERA_SUFFIXES:
        raise ParameterError(
            f"camera file {p} must end in {', '.join(CAMERA_SUFFIXES)} (OpenCV FileStorage "
            "picks the format from it), e.g. camera.yaml"
        )


def check_camera_output(out: PathLike, *, overwrite: bool, inputs: Sequence[PathLike] = ()) -> None:
    """Check ``out`` as a camera file output before the work (see :func:`write_camera_file`).

    Raises:
        ParameterError: the suffix is not one FileStorage knows.
        OutputError: ``out`` is an input, or exists and may not be replaced.
    """
    from labeltools._io import check_output

    final = Path(out)
    _check_suffix(final)
    check_output(final, overwrite=overwrite, inputs=inputs, kind="camera")


def write_camera_file(
    text: str,
    out: PathLike,
    *,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Write the camera file ``text`` to ``out``, atomically; check it reads back.

    The output rules of :mod:`labeltools._io` (kind ``camera``): never an input, one writer
    at a time, and ``overwrite`` replaces only a camera file labeltools calibrate wrote (its
    ``generator`` key says so), never a folder, a link or someone else's camera file.

    Raises:
        OutputError: ``out`` is an input, exists (without ``overwrite``), or is not a
            labeltools camera file.
    """
    from labeltools._io import atomic_file
    from labeltools.arena import load_camera

    final = Path(out)
    _check_suffix(final)
    with atomic_file(final, overwrite=overwrite, inputs=inputs, kind="camera") as tmp:
        tmp.write_text(text, encoding="utf-8")
        load_camera(tmp)  # must read back; a failure here is a bug
    return final


# ----------------------------------------------------------------------------- coverage image


def coverage_image(
    cal: Calibration, detections: Sequence[Detection], *, width: int = 640
) -> UInt8Array:
    """A BGR picture of the image frame: covered cells green, empty ones red, every corner
    seen as a dot (drawn with OpenCV, no plotting library)."""
    import cv2

    w, h = cal.camera.image_width or 1, cal.camera.image_height or 1
    scale = width / w
    img = np.full((round(h * scale), width, 3), 255, dtype=np.uint8)
    rows, cols = cal.coverage.shape
    for r in range(rows):
        for c in range(cols):
            x0, x1 = round(c * width / cols), round((c + 1) * width / cols)
            y0, y1 = round(r * img.shape[0] / rows), round((r + 1) * img.shape[0] / rows)
            colour = (200, 235, 200) if cal.coverage[r, c] else (200, 200, 245)
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, thickness=-1)
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (160, 160, 160), thickness=1)
    for d in detections:
        for u, v in d.image_points * scale:
            cv2.circle(img, (round(u), round(v)), 2, (60, 60, 60), thickness=-1)
    return img


# ----------------------------------------------------------------------------- the step


@dataclass(frozen=True)
class CalibrationReport:
    """What :func:`calibrate` did (a :class:`~labeltools._typing.StepReport`)."""

    path: Path
    source: str
    calibration: Calibration
    views: tuple[str, ...]
    n_frames: int
    n_looked: int
    n_found: int
    warnings: tuple[str, ...] = field(default=())
    from_video: bool = False

    def coverage_map(self) -> str:
        """The coverage grid as text, ``#`` where a corner was seen."""
        return "\n".join(
            "  " + "".join("#" if v else "." for v in row) for row in self.calibration.coverage
        )

    def summary(self) -> str:
        cal = self.calibration
        cam = cal.camera
        k = cam.camera_matrix
        d = cam.dist_coeffs
        worst = int(np.argmax(cal.per_view_rms))
        unit = "frames" if self.from_video else "images"
        looked = f"{self.n_found} of {self.n_looked} {unit}"
        if self.n_looked != self.n_frames:
            looked += f" looked at ({self.n_frames} read)"
        return (
            f"Calibrated {cam.image_width}x{cam.image_height} from {len(self.views)} views of "
            f"{cal.board.text} (the board was found in {looked}; {cal.n_corners} corners): "
            f"RMS {cal.rms:.3f} px, worst view {self.views[worst]} "
            f"{cal.per_view_rms[worst]:.3f} px.\n"
            f"fx {k[0, 0]:.2f}, fy {k[1, 1]:.2f}, cx {k[0, 2]:.2f}, cy {k[1, 2]:.2f} px; "
            f"k1 {d[0]:.4f}, k2 {d[1]:.4f}, p1 {d[2]:.5f}, p2 {d[3]:.5f}, k3 {d[4]:.4f}"
            f"{' (fixed)' if cal.fix_k3 else ''}.\n"
            f"Corners seen in {int(cal.coverage.sum())} of {cal.coverage.size} cells "
            f"({cal.coverage_fraction:.0%}):\n{self.coverage_map()}"
        )

    def to_json(self) -> dict[str, Any]:
        cal = self.calibration
        return {
            "step": "calibrate",
            "source": self.source,
            "camera_file": str(self.path),
            "board": cal.board.text,
            "image_size": [cal.camera.image_width, cal.camera.image_height],
            "camera_matrix": cal.camera.camera_matrix.tolist(),
            "distortion_coefficients": cal.camera.dist_coeffs.tolist(),
            "rms_px": cal.rms,
            "per_view_rms_px": dict(zip(self.views, cal.per_view_rms.tolist(), strict=True)),
            "coverage": cal.coverage_fraction,
            "fix_k3": cal.fix_k3,
            "frames_read": self.n_frames,
            "frames_looked_at": self.n_looked,
            "frames_with_board": self.n_found,
            "from_video": self.from_video,
            "warnings": list(self.warnings),
        }


def calibrate(
    source: PathLike,
    board: str | BoardSpec,
    out: PathLike,
    *,
    options: CalibrateOptions | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    **overrides: Unpack[CalibrateParams],
) -> tuple[Path, CalibrationReport]:
    """Calibrate the camera that took ``source`` (a folder of images or a video) and write
    the camera file ``out`` (``.yaml``, ``.yml``, ``.xml`` or ``.json``).

    Args:
        board: a board spec (:func:`parse_board`) or a parsed one.
        options: see :class:`~labeltools.rig.options.CalibrateOptions` (default: its
            defaults): ``max_views``, ``fix_k3``, ``min_coverage``, ``max_rms``, ``force``.
        progress: called with 1 per frame read.
        **overrides: single fields of ``options`` by name, replacing those of ``options``.

    Raises:
        ParameterError: a bad board spec, suffix or option value.
        InputError: unreadable source, too few views with the board, or poor coverage.
        OutputError: see :func:`write_camera_file`.
    """
    spec = parse_board(board) if isinstance(board, str) else board
    final = Path(out)
    _check_suffix(final)
    opts = resolved("calibrate", CalibrateOptions, options, overrides)
    check_camera_output(final, overwrite=overwrite, inputs=[source])  # refuse before the work
    scan = scan_frames(source, spec, progress=progress)
    n_found = sum(d is not None for d in scan.detections)
    if n_found < MIN_VIEWS:
        counted = (
            "squares across x down, the dictionary"
            if spec.kind == "charuco"
            else "inner corners across x down; a chessboard must be wholly in view"
        )
        raise InputError(
            f"the board {spec.text} was found in {n_found} of the {len(scan.names)} images "
            f"looked at in {source}; calibration needs at least {MIN_VIEWS}: check the board "
            f"spec ({counted}) against the print, and that the board is in view and sharp"
        )
    chosen = select_views(scan, spec, max_views=opts.max_views)
    views = [d for d in (scan.detections[i] for i in chosen) if d is not None]
    names = tuple(scan.names[i] for i in chosen)
    cal = calibrate_views(views, scan.image_size, spec, fix_k3=opts.fix_k3)
    warnings = check_calibration(
        cal, names, min_coverage=opts.min_coverage, max_rms=opts.max_rms, force=opts.force
    )
    for w in warnings:
        log.info("calibrate: %s", w)
    text = camera_file_text(cal, suffix=final.suffix)
    write_camera_file(text, final, overwrite=overwrite, inputs=[source])
    report = CalibrationReport(
        path=final,
        source=str(source),
        calibration=cal,
        views=names,
        n_frames=scan.n_frames,
        n_looked=len(scan.names),
        n_found=n_found,
        warnings=warnings,
        from_video=not Path(source).is_dir(),
    )
    return final, report
