"""What :func:`~labeltools.synth.render_session` wrote: :class:`SessionInfo`, a step report."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from labeltools.arena import ArenaSpec
from labeltools.synth.scene import SynthCamera
from labeltools.synth.spec import SessionSpec

__all__ = [
    "ARENA_FILE",
    "CAMERA_FILE",
    "ONBOARD_CAMERA_FILE",
    "ONBOARD_DIR",
    "ONBOARD_TRUTH",
    "SESSION_JSON",
    "TIMES",
    "TRUTH",
    "VIDEO",
    "Occlusion",
    "SessionInfo",
]

#: What a session directory holds (see :mod:`labeltools.synth.session`).
VIDEO = "overhead.mp4"
TIMES = "overhead_times.csv"
ARENA_FILE = "arena.toml"
CAMERA_FILE = "camera.yaml"
TRUTH = "truth.parquet"
ONBOARD_DIR = "onboard"
ONBOARD_TRUTH = "onboard_truth.parquet"
ONBOARD_CAMERA_FILE = "onboard_camera.yaml"
SESSION_JSON = "session.json"


@dataclass(frozen=True)
class Occlusion:
    """Anchor ``anchor_id`` is covered in overhead frames ``start_frame <= i < stop_frame``."""

    anchor_id: int
    start_frame: int
    stop_frame: int
    start_ns: int
    stop_ns: int
    """Timestamp of the first frame after the window (or one period past the last frame)."""


@dataclass(frozen=True, eq=False)
class SessionInfo:
    """What :func:`~labeltools.synth.render_session` wrote, and with which parameters.

    A step report (:class:`~labeltools._typing.StepReport`): ``warnings``, ``summary()``
    and ``to_json()``.
    """

    root: Path
    video: Path
    times: Path
    arena_file: Path
    camera_file: Path
    truth: Path
    onboard_dir: Path
    onboard_truth: Path
    session_json: Path
    seed: int
    n_frames: int
    n_onboard: int
    width: int
    height: int
    fps: float
    robot_height: float
    distort: bool
    occlusion: Occlusion | None
    onboard_hz: float
    onboard_offset_ns: int
    """Onboard clock minus overhead clock."""
    first_ns: int
    last_ns: int
    arena: ArenaSpec
    camera: SynthCamera
    render_seconds: float
    spec: SessionSpec
    """The spec the session was rendered from."""
    warnings: tuple[str, ...] = ()
    """Nothing a rendering does deserves a warning today; here for the report protocol."""

    @property
    def onboard_camera_file(self) -> Path:
        """The onboard camera (intrinsics and mount) for ``sync --onboard-camera``."""
        return self.root / ONBOARD_CAMERA_FILE

    def summary(self) -> str:
        """One paragraph: what was rendered, with which camera, where the truth is."""
        duration = (self.last_ns - self.first_ns) / 1e9
        occ = self.occlusion
        occ_text = (
            f"anchor {occ.anchor_id} is covered in frames {occ.start_frame}-{occ.stop_frame - 1}"
            if occ is not None and occ.stop_frame > occ.start_frame
            else "no anchor is covered"
        )
        lens = "with radial distortion" if self.distort else "without distortion"
        cam = self.camera
        return (
            f"Rendered {self.n_frames} overhead frames ({self.width}x{self.height}, "
            f"{self.fps:g} fps, {duration:.1f} s, {lens}) and {self.n_onboard} onboard images "
            f"({self.onboard_hz:g} Hz, onboard clock {self.onboard_offset_ns / 1e6:+g} ms) into "
            f"{self.root} in {self.render_seconds:.1f} s; seed {self.seed}, robot marker at "
            f"{self.robot_height:g} mm, camera {cam.height:g} mm high, tilt {cam.tilt_deg:g} deg, "
            f"azimuth {cam.azimuth_deg:g} deg, focal {cam.spec.focal:.0f} px; {occ_text}. "
            f"Ground truth: {self.truth.name} (overhead "
            f"frames) and {self.onboard_truth.name} (onboard images, overhead time)."
        )

    def to_json(self) -> dict[str, Any]:
        """The spec, the counts, the clock span, the occlusion and the camera placement."""
        cam = self.camera
        return {
            "root": str(self.root),
            "spec": asdict(self.spec),
            "n_onboard": self.n_onboard,
            "onboard_offset_ns": self.onboard_offset_ns,
            "first_ns": self.first_ns,
            "last_ns": self.last_ns,
            "occlusion": None if self.occlusion is None else asdict(self.occlusion),
            "camera": {
                "height_mm": cam.height,
                "tilt_deg": cam.tilt_deg,
                "azimuth_deg": cam.azimuth_deg,
                "focal_px": float(cam.spec.focal),
            },
            "render_seconds": self.render_seconds,
            "warnings": list(self.warnings),
        }
