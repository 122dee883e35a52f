"""A dataset split as a PyTorch map-style dataset: :class:`PoseDataset`, :func:`collate`.

:class:`PoseDataset` is plain numpy and needs no torch: ``torch.utils.data.DataLoader``
accepts any object with ``__len__`` and ``__getitem__`` and collates numpy arrays into
tensors itself. Only :func:`collate` imports torch. Predictions go back through the
dataset's normaliser into a Parquet file that ``labeltools report --predictions`` reads
(:meth:`PoseDataset.write_predictions`, :func:`write_predictions`).

The module is ``labeltools.torch``; ``import torch`` in it still means PyTorch (absolute
imports), and ``import labeltools`` never imports this module or torch.
"""

from __future__ import annotations

import operator
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, TypeAlias

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from labeltools._typing import PathLike, UInt8Array
from labeltools.dataset import SPLIT_NAMES, Dataset, read_dataset, value_counts
from labeltools.errors import DependencyError, InputError, ParameterError
from labeltools.targets import NORMALIZE_METHODS, YAW_ENCODINGS, Normalizer

if TYPE_CHECKING:
    import pandas as pd
    import torch

__all__ = ["Batch", "PoseDataset", "Sample", "TargetSpec", "collate", "write_predictions"]

Float32Array: TypeAlias = npt.NDArray[np.float32]
#: What ``targets=`` accepts: encode_pose options, a fitted Normalizer, or a function of
#: the frames table returning one target row per frame.
TargetSpec: TypeAlias = Mapping[str, Any] | Normalizer | Callable[["pd.DataFrame"], npt.ArrayLike]

_TARGET_OPTIONS = ("normalize", "yaw", "columns")
_PRED_COLUMNS = ("frame_id", "x", "y", "yaw")


class Sample(NamedTuple):
    """One item of a :class:`PoseDataset`."""

    image: Float32Array
    """float32 (C, H, W) in [0, 1]; C is 1 for grayscale, else 3 (RGB)."""
    target: npt.NDArray[Any]
    """float32 (len(target_columns),) for pose targets; a callable's row otherwise."""
    frame_id: str


class Batch(NamedTuple):
    """A batch made by :func:`collate`."""

    images: torch.Tensor
    """float32 (B, C, H, W)."""
    targets: torch.Tensor
    frame_ids: list[str]


class PoseDataset:
    """One split of a dataset as (image, target, frame_id) samples, in frame order.

    Example::

        from torch.utils.data import DataLoader
        from labeltools.torch import PoseDataset, collate

        train = PoseDataset("final", split="train", size=(160, 120), grayscale=True,
                            targets={"normalize": "median", "yaw": "sincos"})
        val = PoseDataset("final", split="val", size=(160, 120), grayscale=True,
                          targets=train.normalizer)
        loader = DataLoader(train, batch_size=64, shuffle=True, num_workers=4,
                            collate_fn=collate)
        for images, targets, frame_ids in loader: ...

    Items are :class:`Sample` tuples; DataLoader's default collate also keeps the frame
    ids (as a list), :func:`collate` names the fields. Order is the dataset's frame order
    (shuffle in the DataLoader). Images are read when an item is asked for, so the object
    pickles small and every DataLoader worker opens its own files.

    Augmentation: ``transform`` receives each image as uint8 (H, W, C) after resizing (C
    is 1 for grayscale) and returns a uint8 (H, W) or (H, W, C) image. Recipes of the
    kind used to train CNN localisers on small Botball-table datasets (examples, not
    dependencies)::

        import random

        def brightness(img):  # random gain of -40 % .. +40 %
            return np.clip(img * random.uniform(0.6, 1.4), 0, 255).astype(np.uint8)

        def motion_blur(img):  # horizontal blur of 1-7 px, as from a turning robot
            k = random.randint(1, 7)
            return cv2.filter2D(img, -1, np.full((1, k), 1 / k, np.float32))

        def augment(img):
            return motion_blur(brightness(img))

        train = PoseDataset(ds, split="train", size=(160, 120), transform=augment)

    Draw with ``random`` (or ``np.random``) inside the transform: DataLoader seeds both
    per worker, whereas a ``np.random.Generator`` made outside it is copied into every
    worker, which then all draw the same numbers. Under the "spawn" start method (macOS, Windows)
    the transform must be picklable: a module-level function, not a lambda. Augment the
    training split only.

    Args:
        ds_or_path: a :class:`~labeltools.dataset.Dataset` or a dataset folder.
        split: ``"train"``, ``"val"``, ``"test"`` (the ``split`` column), or None for every
            frame. Required, so that training on test frames is never a default.
        size: (width, height) to resize every image to (OpenCV area interpolation), or
            None to keep the stored size (then all images must share it to be batched).
        grayscale: one channel instead of three (RGB).
        transform: augmentation hook, see above.
        targets: encode_pose options (``normalize``, ``yaw``, ``columns``; the default
            ``None`` is ``{}``: positions as stored, yaw in radians), fitted on the
            dataset's **train** split whatever ``split`` is (on the selected frames if
            the dataset has no train frames); or a fitted :class:`Normalizer` (e.g.
            ``train.normalizer``); or a function ``frames -> array`` with one row per
            frame (floats become float32, integers such as class indices stay integers;
            :attr:`normalizer` is then None).

    Raises:
        ParameterError: a bad ``split`` name, ``size``, ``transform`` or ``targets``.
        InputError: the split has no frames (the message lists the splits there are), or
            the poses cannot be encoded (non-finite, unknown rooms).
    """

    def __init__(
        self,
        ds_or_path: Dataset | PathLike,
        *,
        split: str | None,
        size: tuple[int, int] | None = None,
        grayscale: bool = False,
        transform: Callable[[UInt8Array], npt.ArrayLike] | None = None,
        targets: TargetSpec | None = None,
    ) -> None:
        ds = ds_or_path if isinstance(ds_or_path, Dataset) else read_dataset(ds_or_path)
        self.size = _check_size(size)
        if not isinstance(grayscale, bool | np.bool_):
            raise ParameterError(f"grayscale must be True or False, got {grayscale!r}")
        if transform is not None and not callable(transform):
            raise ParameterError(
                f"transform must be a function uint8 image -> uint8 image, got "
                f"{type(transform).__name__}"
            )
        self.split = split
        self.grayscale = bool(grayscale)
        self.transform = transform
        self.dataset: Dataset = _select(ds, split)
        """The selected frames (e.g. ``.dataset.frames`` as the truth for scoring)."""
        frames = self.dataset.frames
        self.normalizer: Normalizer | None
        """Decodes model outputs into poses; None when ``targets`` is a function."""
        self.normalizer, self.targets = _targets(ds, frames, targets)
        self.target_columns: tuple[str, ...] = (
            self.normalizer.output_columns if self.normalizer is not None else ()
        )
        # Fixed-width byte strings, not Python str objects: DataLoader workers forked from
        # this process then share these pages instead of copying every object they touch
        # (reference counts are written on read).
        # Resolved through the card's image roots (a derived dataset's image_root, named
        # roots): one clear error now if a root is gone, not one per sample in a worker.
        roots = self.dataset.image_roots()
        roots.check(pa.array(frames["image_path"].astype(str).to_numpy(dtype=object), pa.string()))
        self._root = b""
        files = roots.paths(frames["image_path"].astype(str), resolve=False)
        self._paths = np.asarray([os.fsencode(p) for p in files], dtype=bytes)
        self._ids = np.asarray([str(v).encode() for v in frames["frame_id"]], dtype=bytes)

    def __len__(self) -> int:
        return len(self._ids)

    def __getitem__(self, index: int) -> Sample:
        import cv2

        from labeltools.dataset import read_image

        n = len(self)
        i = operator.index(index)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"index {index} is out of range for {n} frames")
        fid = self._ids[i].decode()
        path = Path(os.fsdecode(os.path.join(self._root, self._paths[i])))
        img = read_image(cv2, path, grayscale=self.grayscale, frame=fid)
        if self.size is not None and (img.shape[1], img.shape[0]) != self.size:
            img = np.asarray(cv2.resize(img, self.size, interpolation=cv2.INTER_AREA), np.uint8)
        if img.ndim == 2:
            img = img[:, :, None]
        if self.transform is not None:
            img = self._apply_transform(img, fid)
        chw = np.empty((img.shape[2], img.shape[0], img.shape[1]), dtype=np.float32)
        # Divide (not multiply by 1/255): 255 maps to exactly 1.0.
        np.divide(img.transpose(2, 0, 1), np.float32(255.0), out=chw)
        return Sample(chw, self.targets[i], fid)

    def _apply_transform(self, img: UInt8Array, fid: str) -> UInt8Array:
        assert self.transform is not None
        out = np.asarray(self.transform(img))
        if out.ndim == 2:
            out = out[:, :, None]
        if out.dtype != np.uint8 or out.ndim != 3 or out.shape[2] != img.shape[2]:
            raise ParameterError(
                f"transform returned a {out.dtype} array of shape {out.shape} for frame {fid}; "
                f"it must return uint8 (H, W) or (H, W, {img.shape[2]}) like its input: end "
                "it with np.clip(img, 0, 255).astype(np.uint8)"
            )
        return out

    @property
    def frame_ids(self) -> list[str]:
        """Frame ids in item order."""
        return [v.decode() for v in self._ids]

    def decode(self, frame_ids: Sequence[str], outputs: Any) -> pd.DataFrame:
        """Model outputs (in target space) as poses: frame_id, x, y[, z], yaw.

        ``outputs`` is (n, len(target_columns)), a numpy array or a torch tensor (detached
        here), row i for ``frame_ids[i]``. Positions come out in the dataset's units and
        yaw in radians, through :attr:`normalizer` (with each frame's room for per-room
        normalisers).

        Raises:
            ParameterError: no normaliser (``targets`` was a function), or lengths differ.
            InputError: a frame id that is not in this split.
        """
        import pandas as pd

        if self.normalizer is None:
            raise ParameterError(
                "this PoseDataset's targets came from a function, so it cannot decode "
                "outputs; build a DataFrame of frame_id, x, y, yaw yourself and pass it to "
                "labeltools.torch.write_predictions"
            )
        arr = _numpy(outputs)
        ids = [str(v) for v in frame_ids]
        if arr.ndim == 1:
            arr = arr[None, :] if len(ids) == 1 else arr[:, None]
        if len(ids) != len(arr):
            raise ParameterError(
                f"got {len(ids):,} frame ids for {len(arr):,} output rows; collect both from "
                "the same batches (ids += batch.frame_ids)"
            )
        rooms = None
        if self.normalizer.method == "minmax-room":
            frames = self.dataset.frames
            known = dict(
                zip(frames["frame_id"].astype(str), frames["room"].astype(str), strict=True)
            )
            missing = [f for f in ids if f not in known]
            if missing:
                raise InputError(
                    f"{len(missing):,} frame id(s) are not in this split (first: {missing[0]!r})"
                    "; decode outputs with the PoseDataset that produced them"
                )
            rooms = [known[f] for f in ids]
        poses = self.normalizer.inverse(arr, rooms=rooms)
        cols = {c: poses[:, j] for j, c in enumerate(self.normalizer.columns)}
        return pd.DataFrame({"frame_id": ids, **cols, "yaw": poses[:, -1]})

    def write_predictions(self, path: PathLike, frame_ids: Sequence[str], outputs: Any) -> Path:
        """Decode ``outputs`` (see :meth:`decode`) and write them for ``report --predictions``.

        The file must not exist yet and may not lie inside the dataset folder.
        """
        inputs = [self.dataset.root] if self.dataset.root is not None else []
        return write_predictions(self.decode(frame_ids, outputs), path, inputs=inputs)

    def __repr__(self) -> str:
        shape = "native size" if self.size is None else f"{self.size[0]}x{self.size[1]}"
        chan = "gray" if self.grayscale else "RGB"
        if self.normalizer is not None:
            tgt = f"targets {', '.join(self.target_columns)} (normalize={self.normalizer.method})"
        else:
            tgt = f"targets {self.targets.dtype} {self.targets.shape[1:]} from a function"
        aug = ", transform" if self.transform is not None else ""
        return (
            f"PoseDataset({self.dataset.card.name!r}, split={self.split!r}: {len(self):,} "
            f"frames, {shape} {chan}, {tgt}{aug})"
        )


def collate(samples: Sequence[Sample]) -> Batch:
    """Stack samples into a :class:`Batch` of torch tensors, keeping the frame ids.

    Pass it as ``DataLoader(..., collate_fn=collate)``; needs PyTorch.
    """
    try:
        import torch
    except ImportError as exc:
        raise DependencyError(
            "labeltools.torch.collate needs PyTorch: pip install torch (or "
            "'labeltools[torch]'); PoseDataset itself works without it"
        ) from exc
    images = torch.from_numpy(np.stack([s.image for s in samples]))
    targets = torch.from_numpy(np.stack([np.asarray(s.target) for s in samples]))
    return Batch(images, targets, [str(s.frame_id) for s in samples])


def write_predictions(
    predictions: pd.DataFrame,
    path: PathLike,
    *,
    inputs: Sequence[PathLike] = (),
    overwrite: bool = False,
) -> Path:
    """Write predictions as the Parquet file ``labeltools report --predictions`` reads.

    ``predictions`` has one row per frame: ``frame_id``, ``x``, ``y`` (dataset units) and
    ``yaw`` (radians); other columns are kept. The file is written atomically; with
    ``overwrite`` it replaces only an earlier predictions file (e.g. of the last epoch),
    never anything else. ``inputs`` are folders it may not lie inside (the dataset).

    Raises:
        ParameterError: a required column is missing or a frame id repeats.
        OutputError: ``path`` exists or lies inside an input.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from labeltools._io import atomic_file

    missing = [c for c in _PRED_COLUMNS if c not in predictions.columns]
    if missing:
        raise ParameterError(
            f"predictions lack column(s) {', '.join(missing)}; they need frame_id, x, y "
            "(dataset units) and yaw (radians), e.g. from PoseDataset.decode(ids, outputs)"
        )
    ids = predictions["frame_id"].astype(str)
    if ids.duplicated().any():
        raise ParameterError(
            f"frame id {ids[ids.duplicated()].iloc[0]!r} has more than one prediction; "
            "predict each frame once (no shuffling or drop_last when predicting)"
        )
    df = predictions.assign(frame_id=ids)
    for c in ("x", "y", "yaw"):
        df[c] = df[c].astype(np.float64)
    table = pa.Table.from_pandas(df, preserve_index=False)
    table = table.replace_schema_metadata(
        {**(table.schema.metadata or {}), b"labeltools.table": b"predictions"}
    )
    with atomic_file(path, overwrite=overwrite, inputs=inputs, kind="predictions") as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return Path(path)


# ----------------------------------------------------------------------------- helpers


def _check_size(size: Any) -> tuple[int, int] | None:
    if size is None:
        return None
    ok = (
        isinstance(size, tuple | list)
        and len(size) == 2
        and all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in size)
        and all(int(v) > 0 for v in size)
    )
    if not ok:
        raise ParameterError(
            f"size must be (width, height) in pixels, two positive integers such as "
            f"size=(160, 120); got {size!r}"
        )
    return int(size[0]), int(size[1])


def _split_list(counts: Mapping[str, int]) -> str:
    order = [*SPLIT_NAMES, *sorted(set(counts) - set(SPLIT_NAMES))]
    return ", ".join(f"{k} ({counts[k]:,} frames)" for k in order if k in counts)


def _select(ds: Dataset, split: str | None) -> Dataset:
    where = ds._where()
    if split is None:
        if len(ds) == 0:
            raise InputError(f"{where} has no frames")
        return ds
    if not isinstance(split, str):
        raise ParameterError(f"split must be 'train', 'val', 'test' or None, got {split!r}")
    counts = value_counts(ds.frames, "split")
    if not counts:
        raise InputError(
            f"{where} is not split (no split values); run `labeltools split` on it, or pass "
            f"split=None to use all {len(ds):,} frames"
        )
    if split not in counts:
        if split in SPLIT_NAMES:
            raise InputError(
                f"split {split!r} of {where} has no frames; the splits there are "
                f"{_split_list(counts)}"
            )
        raise ParameterError(
            f"split={split!r} is not a split of {where}; its splits are {_split_list(counts)} "
            "(or split=None for every frame)"
        )
    return ds.splits()[split]


def _targets(
    ds: Dataset, frames: pd.DataFrame, spec: TargetSpec | None
) -> tuple[Normalizer | None, npt.NDArray[Any]]:
    if spec is None:
        spec = {}
    if isinstance(spec, Normalizer):
        return spec, spec.encode(frames, dtype=np.float32)
    if isinstance(spec, Mapping):
        opts = dict(spec)
        unknown = sorted(set(opts) - set(_TARGET_OPTIONS))
        if unknown:
            raise ParameterError(
                f"targets option(s) {', '.join(map(repr, unknown))} are unknown; the options "
                f"are {', '.join(_TARGET_OPTIONS)} (as for encode_pose)"
            )
        normalize = opts.get("normalize")
        if normalize is not None and normalize not in NORMALIZE_METHODS:
            raise ParameterError(
                f"targets normalize={normalize!r} is unknown; use None or one of "
                f"{', '.join(NORMALIZE_METHODS)}"
            )
        yaw = opts.get("yaw", "rad")
        if yaw not in YAW_ENCODINGS:
            raise ParameterError(
                f"targets yaw={yaw!r} is unknown; use one of {', '.join(YAW_ENCODINGS)}"
            )
        columns = opts.get("columns", ("x", "y"))
        if isinstance(columns, str) or not all(isinstance(c, str) for c in columns):
            raise ParameterError(
                f"targets columns must be a list of column names such as ['x', 'y'], got "
                f"{columns!r}"
            )
        # Fit on train frames only, so validation/test targets never shape the scaling.
        train = ds.splits()["train"] if value_counts(ds.frames, "split") else None
        fit_on = train.frames if train is not None and len(train) else frames
        norm = Normalizer.fit(fit_on, normalize=normalize, yaw=yaw, columns=tuple(columns))
        return norm, norm.encode(frames, dtype=np.float32)
    if callable(spec):
        arr = np.asarray(spec(frames))
        if arr.ndim == 0 or len(arr) != len(frames):
            raise ParameterError(
                f"the targets function returned shape {arr.shape} for {len(frames):,} frames; "
                "it must return one row per frame, in frame order"
            )
        if np.issubdtype(arr.dtype, np.floating):
            arr = arr.astype(np.float32)
        elif not np.issubdtype(arr.dtype, np.integer) and arr.dtype != np.bool_:
            raise ParameterError(
                f"the targets function returned {arr.dtype} values; return numbers (floats, "
                "or integer class indices)"
            )
        return None, arr
    raise ParameterError(
        f"targets must be encode_pose options (a dict), a Normalizer or a function of the "
        f"frames, got {type(spec).__name__}"
    )


def _numpy(outputs: Any) -> npt.NDArray[np.float64]:
    if hasattr(outputs, "detach"):  # a torch tensor, possibly on a GPU or needing grad
        outputs = outputs.detach().cpu().numpy()
    return np.asarray(outputs, dtype=np.float64)
