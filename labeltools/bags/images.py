"""Images out of messages: decoding (:func:`decode_image`), encoding and writing the files.

A CompressedImage holding JPEG or PNG data is written as it is unless another format is
asked for; raw ``sensor_msgs/Image`` encodings are converted to OpenCV arrays (row padding
and byte order honoured, Bayer demosaiced, YUV 4:2:2 converted). ``cv2`` is imported inside
the functions.

Encoding (PNG above all: about 8 ms a 640x480 frame, in libpng) releases the GIL, so
:class:`EncodePool` runs it on a few threads while the caller reads the next messages.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import threading
from collections import deque
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, Generic, Literal, TypeAlias, TypeVar, get_args

import numpy as np
import numpy.typing as npt

from labeltools.bags.hints import brief
from labeltools.bags.raw import Buffer, data_of
from labeltools.errors import BagError

if TYPE_CHECKING:
    from concurrent.futures import Future
    from types import TracebackType

    from labeltools.dataset import DatasetWriter

__all__ = [
    "DEFAULT_ENCODE_WORKERS",
    "DEFAULT_IMAGE_FORMAT",
    "IMAGE_FORMATS",
    "JPEG_QUALITY",
    "MAX_ENCODE_WORKERS",
    "RAW_ENCODINGS",
    "EncodePool",
    "ImageFiles",
    "ImageFormat",
    "decode_image",
    "encode_compressed",
    "encode_raw",
    "kept_as_is",
]

log = logging.getLogger(__name__)

ImageFormat: TypeAlias = Literal["keep", "jpg", "png"]
#: The values of :data:`ImageFormat`.
IMAGE_FORMATS: tuple[ImageFormat, ...] = get_args(ImageFormat)
#: CompressedImage bytes as they are, raw images as PNG.
DEFAULT_IMAGE_FORMAT: ImageFormat = "keep"
#: JPEG quality when bag-extract encodes a JPEG.
JPEG_QUALITY = 95


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))  # the CPUs this process may run on
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


#: Threads that encode images by default: two, or one on a single-CPU machine (most of the
#: gain on a laptop, little memory). More help on bigger machines until the one thread that
#: reads the recording is the bottleneck.
DEFAULT_ENCODE_WORKERS = min(2, _cpus())
#: Most encode threads accepted.
MAX_ENCODE_WORKERS = 64


_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8\xff"


_RAW_LAYOUT: dict[str, tuple[int, int]] = {
    "rgb8": (3, 1), "bgr8": (3, 1), "rgba8": (4, 1), "bgra8": (4, 1),
    "rgb16": (3, 2), "bgr16": (3, 2), "rgba16": (4, 2), "bgra16": (4, 2),
    "mono8": (1, 1), "mono16": (1, 2),
    "8uc1": (1, 1), "8uc3": (3, 1), "8uc4": (4, 1), "16uc1": (1, 2), "16uc3": (3, 2),
    "bayer_rggb8": (1, 1), "bayer_bggr8": (1, 1), "bayer_gbrg8": (1, 1), "bayer_grbg8": (1, 1),
    "bayer_rggb16": (1, 2), "bayer_bggr16": (1, 2), "bayer_gbrg16": (1, 2),
    "bayer_grbg16": (1, 2),
    "yuv422": (2, 1), "uyvy": (2, 1), "yuv422_yuy2": (2, 1), "yuyv": (2, 1),
}  # fmt: skip

#: Raw ``sensor_msgs/Image`` encodings :func:`decode_image` understands.
RAW_ENCODINGS = tuple(sorted(_RAW_LAYOUT))


def _cv_conversion(cv2: Any, enc: str) -> int | None:
    table = {
        "rgb8": cv2.COLOR_RGB2BGR, "rgb16": cv2.COLOR_RGB2BGR,
        "rgba8": cv2.COLOR_RGBA2BGRA, "rgba16": cv2.COLOR_RGBA2BGRA,
        "bayer_rggb8": cv2.COLOR_BayerRGGB2BGR, "bayer_rggb16": cv2.COLOR_BayerRGGB2BGR,
        "bayer_bggr8": cv2.COLOR_BayerBGGR2BGR, "bayer_bggr16": cv2.COLOR_BayerBGGR2BGR,
        "bayer_gbrg8": cv2.COLOR_BayerGBRG2BGR, "bayer_gbrg16": cv2.COLOR_BayerGBRG2BGR,
        "bayer_grbg8": cv2.COLOR_BayerGRBG2BGR, "bayer_grbg16": cv2.COLOR_BayerGRBG2BGR,
        "yuv422": cv2.COLOR_YUV2BGR_UYVY, "uyvy": cv2.COLOR_YUV2BGR_UYVY,
        "yuv422_yuy2": cv2.COLOR_YUV2BGR_YUY2, "yuyv": cv2.COLOR_YUV2BGR_YUYV,
    }  # fmt: skip
    return table.get(enc)


def _raw_to_cv(msg: Any, *, where: str = "image") -> npt.NDArray[Any]:
    """A raw sensor_msgs/Image as an OpenCV array: BGR, BGRA or gray; uint8 or uint16."""
    import cv2

    enc = str(msg.encoding).strip().lower()
    layout = _RAW_LAYOUT.get(enc)
    if layout is None:
        raise BagError(
            f"{where}: image encoding {msg.encoding!r} is not supported; supported encodings: "
            + ", ".join(RAW_ENCODINGS)
        )
    channels, depth = layout
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    row = w * channels * depth
    if h == 0 or w == 0:
        raise BagError(f"{where}: image is empty ({w}x{h})")
    if step < row or data.size < (h - 1) * step + row:
        raise BagError(
            f"{where}: {w}x{h} {enc} image needs rows of {row} bytes but has step {step} and "
            f"{data.size} data bytes; the message is malformed"
        )
    # Rows may be padded (step > row): a strided view drops the padding without copying.
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, row), strides=(step, 1))
    rows = np.ascontiguousarray(rows)
    if depth == 2:
        dt = np.dtype(">u2") if int(msg.is_bigendian) else np.dtype("<u2")
        img: npt.NDArray[Any] = rows.view(dt).astype(np.uint16, copy=False)
    else:
        img = rows
    img = img.reshape(h, w, channels) if channels > 1 else img.reshape(h, w)
    conv = _cv_conversion(cv2, enc)
    if conv is not None:
        img = cv2.cvtColor(img, conv)
    return img


def decode_image(msg: Any, *, where: str = "image") -> npt.NDArray[Any]:
    """Pixels of a sensor_msgs Image or CompressedImage message.

    Returns (H, W) gray or (H, W, 3|4) RGB(A) arrays, uint8 or uint16 (16-bit encodings),
    with row padding (``step``) removed and byte order (``is_bigendian``) applied; Bayer
    mosaics are demosaiced and YUV 4:2:2 converted to RGB.

    Raises:
        BagError: an unsupported encoding or a malformed/undecodable message.
    """
    import cv2

    img = (
        _compressed_to_cv(data_of(msg), str(msg.format), where=where)
        if hasattr(msg, "format")
        else _raw_to_cv(msg, where=where)
    )
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def _compressed_payload(data: Buffer, fmt: str) -> tuple[Buffer, str | None]:
    """(encoded bytes, 'jpg' | 'png' | None) of a CompressedImage, by magic then format."""
    if data[:3] == _JPEG_MAGIC:
        return data, "jpg"
    if data[:8] == _PNG_MAGIC:
        return data, "png"
    # compressedDepth (image_transport) puts a 12-byte config header before the PNG.
    if "compresseddepth" in fmt.lower() and data[12:20] == _PNG_MAGIC:
        return data[12:], "png"
    return data, None


def _compressed_to_cv(data: Buffer, fmt: str, *, where: str) -> npt.NDArray[Any]:
    import cv2

    payload, _ = _compressed_payload(data, fmt)
    with _c_stderr() as said:
        img = cv2.imdecode(np.frombuffer(payload, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        why = f": {brief(said(), 120)}" if said() else ""
        raise BagError(
            f"{where}: CompressedImage with format {fmt!r} cannot be decoded ({len(payload)} "
            f"bytes{why}); the image data is damaged"
        )
    return np.asarray(img)


@contextlib.contextmanager
def _c_stderr() -> Iterator[Callable[[], str]]:
    """Collect what C libraries write to file descriptor 2 meanwhile (libpng and libjpeg
    print their complaints about a damaged image there, around labeltools' own error line).

    Yields a function returning the text (after the block). Whatever another thread writes
    to fd 2 in the meantime is collected too. fd 2 is one per process, so encode threads
    take turns here (the decode is serialised; their encodes are not).
    """
    import tempfile

    with _STDERR_LOCK:
        text = ""
        try:
            saved = os.dup(2)
        except OSError:  # no fd 2 to redirect: nothing can be printed either
            yield lambda: text
            return
        with tempfile.TemporaryFile() as sink:
            os.dup2(sink.fileno(), 2)
            try:
                yield lambda: text
            finally:
                os.dup2(saved, 2)
                os.close(saved)
                sink.seek(0)
                raw = sink.read(4096)
                text = raw.decode("utf-8", "replace")
                # OpenCV's log prefix ("[ WARN:0@0.1] global grfmt_png.cpp:855 ") says nothing
                text = " ".join(re.sub(r"\[ *WARN:[^\]]*\] *(global +\S+ +)?", "", text).split())
                if text:
                    log.debug("image decoder said: %s", text)


#: fd 2 is one per process: threads redirecting it take turns.
_STDERR_LOCK = threading.Lock()


def encode_compressed(
    data: Buffer, fmt: str, image_format: ImageFormat, *, quality: int, where: str
) -> tuple[Buffer, str]:
    """(file bytes, extension) of one CompressedImage for ``image_format``."""
    kept = kept_as_is(data, fmt, image_format)
    if kept is not None:
        return kept  # passed through unchanged: no re-encode
    return _encode_cv(_compressed_to_cv(data, fmt, where=where), image_format, quality, where)


def kept_as_is(data: Buffer, fmt: str, image_format: ImageFormat) -> tuple[Buffer, str] | None:
    """(file bytes, extension) of a CompressedImage whose bytes are written as they are for
    ``image_format`` (JPEG or PNG data, no conversion asked); None if it must be re-encoded."""
    payload, kind = _compressed_payload(data, fmt)
    if kind is not None and image_format in ("keep", kind):
        return payload, kind
    return None


def encode_raw(
    msg: Any, image_format: ImageFormat, *, quality: int, where: str
) -> tuple[bytes, str]:
    """(file bytes, extension) of one raw sensor_msgs/Image for ``image_format``."""
    return _encode_cv(_raw_to_cv(msg, where=where), image_format, quality, where)


def _encode_cv(
    img: npt.NDArray[Any], image_format: ImageFormat, quality: int, where: str
) -> tuple[bytes, str]:
    import cv2

    ext = "png" if image_format in ("keep", "png") else "jpg"
    if ext == "jpg":
        if img.dtype != np.uint8:
            raise BagError(
                f"{where}: a 16-bit image cannot be stored as JPEG without losing depth; "
                "use image_format='png' or image_format='keep'"
            )
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise BagError(f"{where}: OpenCV could not encode the image as {ext}")
    return buf.tobytes(), ext


_WRITE_FLAGS = (
    os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)
)


class ImageFiles:
    """Writes one sequence's image files into ``images/<sequence>/`` of a dataset being built:
    one open, write and close per file, from a view of the message bytes (no copy)."""

    def __init__(self, writer: DatasetWriter, sequence: str) -> None:
        from labeltools.dataset import IMAGES_DIR

        folder = writer.images_dir / sequence
        folder.mkdir(parents=True, exist_ok=True)
        self._dir = os.fspath(folder) + os.sep
        self._rel = f"{IMAGES_DIR}/{sequence}/"

    def write(self, name: str, data: Buffer) -> str:
        """Write ``data`` as ``name``; return its dataset-relative path."""
        fd = os.open(self._dir + name, _WRITE_FLAGS, 0o666)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
        finally:
            os.close(fd)
        return self.relative(name)

    def relative(self, name: str) -> str:
        """The dataset-relative path of the file ``name``."""
        return self._rel + name

    def remove(self, name: str) -> None:
        """Delete the file ``name`` written before."""
        os.unlink(self._dir + name)


_T = TypeVar("_T")


class EncodePool(Generic[_T]):
    """Runs jobs (encode one image and write its file) on ``workers`` threads, results in
    the order the jobs were given; with one worker, each job runs in the calling thread
    when it is given, as a plain loop would.

    At most ``2 * workers`` jobs are queued or running (each holds one frame), so memory
    stays bounded however fast the caller reads. Use it as a context manager: leaving the
    block waits for the running jobs (a few milliseconds each) and drops the queued ones,
    so no thread writes into the output after an error or Ctrl-C has removed it.
    """

    def __init__(self, workers: int) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._limit = 2 * workers
        self._pending: deque[Future[_T]] = deque()
        self._executor = (
            ThreadPoolExecutor(max_workers=workers, thread_name_prefix="labeltools-encode")
            if workers > 1
            else None
        )

    def submit(self, job: Callable[[], _T]) -> list[_T]:
        """Give ``job``; return the results of the oldest jobs that had to finish to make
        room for it (in order), or that have finished already.

        Raises:
            Whatever a job raised, when its result comes up in order.
        """
        if self._executor is None:
            return [job()]
        done = []
        while len(self._pending) >= self._limit:
            done.append(self._pop())
        self._pending.append(self._executor.submit(job))
        while self._pending and self._pending[0].done():
            done.append(self._pop())
        return done

    def finish(self) -> list[_T]:
        """Wait for every job given; return the results not returned yet, in order."""
        done = []
        while self._pending:
            done.append(self._pop())
        return done

    def _pop(self) -> _T:
        fut = self._pending.popleft()
        try:
            return fut.result()
        except BaseException:
            self._pending.clear()  # later jobs: what they do no longer matters
            raise

    def __enter__(self) -> EncodePool[_T]:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if isinstance(exc, Exception):
                # The caller failed on a later frame (a damaged message, say): an error of an
                # earlier job is what a plain loop would have stopped at, so it wins.
                for fut in self._pending:
                    if (first := fut.exception()) is not None:
                        raise first from exc
        finally:
            self.close()

    def close(self) -> None:
        """Drop the jobs not started, wait for the running ones; no job runs after this."""
        self._pending.clear()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
