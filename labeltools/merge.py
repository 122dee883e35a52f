"""Combine datasets of different recordings into one: ``labeltools merge``.

Sessions, rooms or the shards of one cluster job each give a dataset; :func:`merge_datasets`
checks that they can live in one (the same units, schema major version, onboard camera and
arena where both cards say, no sequence, frame id or image path in two of them, extra
columns in every input or none) and writes one dataset, by default in the parts layout
(:mod:`labeltools.parts`), one part per sequence.

Provenance: the output card's ``provenance`` is one ``merge`` step. Its ``parameters``
list the inputs (as given) and the layout, its ``inputs`` map each input to its
fingerprint, and its ``summary`` holds ``per_input``: for each input its path, card name,
rows, sequences and its whole ``provenance`` (the steps that made it). In the parts layout
each part's Parquet metadata also keeps the provenance of the input it came from.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import pyarrow as pa
import pyarrow.compute as pc

from labeltools._records import attrs
from labeltools._typing import PathLike
from labeltools.errors import InputError, ParameterError, SchemaError
from labeltools.tracking.poses import same_arena

if TYPE_CHECKING:
    from labeltools.card import Card
    from labeltools.dataset import DatasetSource

__all__ = ["MergeInput", "MergeReport", "merge_datasets"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MergeInput:
    """One input of a merge, as the merge step's summary records it."""

    path: str
    name: str
    rows: int
    sequences: tuple[str, ...]
    fingerprint: str
    provenance: tuple[Mapping[str, Any], ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "input": self.path,
            "name": self.name,
            "rows": self.rows,
            "sequences": list(self.sequences),
            "fingerprint": self.fingerprint,
            "provenance": [dict(s) for s in self.provenance],
        }


@dataclass(frozen=True)
class MergeReport:
    """What :func:`merge_datasets` did (a :class:`~labeltools._typing.StepReport`)."""

    output: Path
    layout: Literal["parts", "single"]
    inputs: tuple[MergeInput, ...]
    frames: int
    images_linked: int = 0
    images_copied: int = 0
    warnings: tuple[str, ...] = ()

    @property
    def sequences(self) -> int:
        return sum(len(i.sequences) for i in self.inputs)

    def to_json(self) -> dict[str, Any]:
        return {
            **attrs(self, "frames layout sequences images_linked images_copied"),
            "per_input": [i.to_json() for i in self.inputs],
        }

    def summary(self) -> str:
        per = ", ".join(f"{Path(i.path).name} {i.rows:,}" for i in self.inputs[:6])
        more = f", and {len(self.inputs) - 6} more" if len(self.inputs) > 6 else ""
        how = f"{self.sequences:,} parts in frames/" if self.layout == "parts" else "frames.parquet"
        return (
            f"merge: {len(self.inputs)} datasets -> {self.frames:,} frames of "
            f"{self.sequences:,} sequences ({per}{more}), as {how}. Images: "
            f"{self.images_linked:,} linked, {self.images_copied:,} copied."
        )


def _major(root: Path) -> str:
    import json

    from labeltools.dataset import CARD_NAME

    doc = json.loads((root / CARD_NAME).read_text(encoding="utf-8"))
    return str(doc.get("schema_version", "?")).split(".")[0]


def _sequences(table: pa.Table) -> list[str]:
    col = table.column("sequence")
    if pa.types.is_dictionary(col.type):
        col = col.cast(col.type.value_type)
    out: list[str] = pc.unique(col).to_pylist()  # order of first appearance
    return out


def _plain(col: pa.Array | pa.ChunkedArray) -> pa.ChunkedArray:
    if isinstance(col, pa.Array):
        col = pa.chunked_array([col], type=col.type)
    if pa.types.is_dictionary(col.type):
        col = col.cast(col.type.value_type)
    return col.cast(pa.large_string())


def _first_clash(cols: Sequence[pa.Array | pa.ChunkedArray]) -> tuple[str, int, int] | None:
    """A value in two of ``cols`` (each without repeats) and the first two holding it."""
    import numpy as np

    plain = [_plain(c) for c in cols]
    values = pa.chunked_array([ch for c in plain for ch in c.chunks], type=pa.large_string())
    owner = np.repeat(np.arange(len(cols), dtype=np.int64), [len(c) for c in plain])
    # One pass over every input (not one per pair): a value held by two inputs has two owners.
    t = pa.table({"v": values, "i": owner})
    g = t.group_by("v", use_threads=False).aggregate([("i", "min"), ("i", "max")])
    bad = g.filter(pc.not_equal(g["i_min"], g["i_max"]))
    if bad.num_rows == 0:
        return None
    return str(bad["v"][0].as_py()), int(bad["i_min"][0].as_py()), int(bad["i_max"][0].as_py())


def _check_unique(srcs: Sequence[DatasetSource]) -> None:
    """Refuse a sequence, frame id or image path that two inputs hold, naming both."""
    checks = (
        ("sequence", lambda s: pc.unique(s.table.column("sequence")),
         "frame ids must stay unique: merge each recording once (drop it from one input, "
         "or rename the sequence)"),
        ("frame id", lambda s: s.table.column("frame_id"),
         "frame ids must stay unique: re-create one input with other frame ids"),
        ("image", _image_rels,
         "merged images keep their paths: re-create one input with other image names"),
    )  # fmt: skip
    for what, values, fix in checks:
        clash = _first_clash([values(s) for s in srcs])
        if clash is not None:
            v, i, j = clash
            shown = repr(v) if what != "image" else v
            raise InputError(f"{what} {shown} is in both {srcs[i].root} and {srcs[j].root}; {fix}")


def _check_pair(a: DatasetSource, b: DatasetSource) -> None:
    """Raise the first disagreement of the cards and columns of ``a`` and ``b``, naming both."""
    from labeltools.schema import FRAMES

    pair = f"{a.root} and {b.root}"
    if a.units != b.units:
        raise InputError(
            f"{a.root} is in {a.units} but {b.root} in {b.units}; merge datasets of one unit: "
            "re-create one of them in the other's units"
        )
    if _major(a.root) != _major(b.root):
        raise SchemaError(
            f"{pair} have schema major versions {_major(a.root)} and {_major(b.root)}; "
            "re-create the older one with this labeltools"
        )
    ca, cb = a.card.camera, b.card.camera
    if ca is not None and cb is not None and ca.to_json() != cb.to_json():
        raise InputError(
            f"{pair} have different onboard cameras (card onboard_camera); merge datasets "
            "of one camera, or set the same camera file on both"
        )
    ra, rb = a.card.extra.get("arena"), b.card.extra.get("arena")
    if ra is not None and rb is not None and not same_arena(ra, rb):
        raise InputError(
            f"{pair} have different arenas (card extra.arena); merge datasets of one arena"
        )
    fa, fb = a.table.schema, b.table.schema
    for x, y, fx, fy in ((a, b, fa, fb), (b, a, fb, fa)):
        for name in fx.names:
            if name not in fy.names and FRAMES.get(name) is None:
                raise SchemaError(
                    f"column {name} is in {x.root} but not in {y.root}, and it is not an "
                    "optional column of the frames schema; add it to both, or drop it from one"
                )
    for name in fa.names:
        if name in fb.names and fa.field(name).type != fb.field(name).type:
            raise SchemaError(
                f"column {name} is {fa.field(name).type} in {a.root} but "
                f"{fb.field(name).type} in {b.root}; give it one type in both"
            )


def _image_rels(src: DatasetSource) -> pa.Array:
    from labeltools.dataset import IMAGES_DIR

    paths = src.table.column("image_path")
    out: pa.Array = pc.unique(paths.filter(pc.starts_with(paths, IMAGES_DIR + "/")))
    return out


def _missing(root: Path, rel: str) -> str:
    return (
        f"image {rel} is missing from the dataset {root}; restore the file, or drop its frame "
        "and re-run"
    )


def _merged_card(name: str, srcs: Sequence[DatasetSource], warnings: list[str]) -> Card:
    from labeltools.dataset import Card

    columns: dict[str, str] = {}
    extra: dict[str, Any] = {}
    dropped: set[str] = set()
    for s in srcs:
        for k, v in s.card.columns.items():
            columns.setdefault(k, v)
        for k, v in s.card.extra.items():
            if k in dropped:
                continue
            if k not in extra:
                extra[k] = v
            elif isinstance(v, list) and isinstance(extra[k], list):
                extra[k] = [*extra[k], *v]  # e.g. bag-extract's list of bags
            elif extra[k] != v:
                dropped.add(k)
                del extra[k]
    if dropped:
        warnings.append(
            "card extra " + ", ".join(sorted(dropped)) + " differ between the inputs and are "
            "not kept (the merge step's summary keeps each input's provenance)"
        )
    camera = next((s.card.camera for s in srcs if s.card.camera is not None), None)
    return Card(
        name=name,
        units=srcs[0].units,
        columns=columns,
        extra=extra,
        camera=camera,
        image_roots=_merged_roots(srcs),
    )


def _merged_roots(srcs: Sequence[DatasetSource]) -> dict[str, str]:
    """The named image roots of every input (:mod:`labeltools.image_roots`); one path each."""
    roots: dict[str, str] = {}
    first: dict[str, Path] = {}
    for s in srcs:
        for name, path in s.image_roots().effective_named().items():
            if name in roots and roots[name] != path:
                raise InputError(
                    f"image root {name!r} is {roots[name]} in {first[name]} but {path} in "
                    f"{s.root}; merge datasets whose roots of one name are one folder"
                )
            roots.setdefault(name, path)
            first.setdefault(name, s.root)
    return roots


def merge_datasets(
    inputs: Sequence[PathLike],
    out: PathLike,
    *,
    layout: Literal["parts", "single"] = "parts",
    overwrite: bool = False,
) -> MergeReport:
    """Merge the datasets ``inputs`` (of different recordings) into the dataset ``out``.

    Rows keep their input order: the parts (or, with ``layout="single"``, the blocks of
    frames.parquet) follow the inputs in order, and each input's sequences in order of
    first appearance. Images under each input's ``images/`` (or under the folder its
    card's ``image_root`` references) are hard-linked (copied across filesystems) at the
    same paths, so the merge holds its own; named image roots (``@NAME/...`` paths) are
    kept, and must be one folder per name. See the module doc for the checks and the
    provenance.

    Raises:
        InputError: the inputs disagree (units, sequences, frame ids, images, camera, arena).
        SchemaError: schema versions or columns disagree.
        OutputError: ``out`` is an input, or exists and ``overwrite`` is not given.
    """
    from labeltools._io import claim_output
    from labeltools.dataset import SIDECARS, Step, open_dataset, open_writer
    from labeltools.image_roots import image_inputs
    from labeltools.image_roots import link_images as _link_images
    from labeltools.parts import write_part

    if layout not in ("parts", "single"):
        raise ParameterError(f"layout must be 'parts' or 'single', got {layout!r}")
    if not inputs:
        raise ParameterError("merge needs at least one input dataset")
    paths = [Path(p) for p in inputs]
    resolved = [p.resolve() for p in paths]
    for i, p in enumerate(resolved):
        if p in resolved[:i]:
            raise ParameterError(f"{paths[i]} is given twice; give each input once")
    # The folders whose images an input references may not be replaced either.
    guarded = [*paths, *(held for p in paths for held in image_inputs(p))]
    warnings: list[str] = []
    with contextlib.ExitStack() as stack:
        final = stack.enter_context(
            claim_output(out, overwrite=overwrite, inputs=guarded, kind="dataset")
        )
        srcs = [open_dataset(p, with_fingerprint=True) for p in paths]
        for other in srcs[1:]:  # the cards' facts agree with the first input's, or stop
            _check_pair(srcs[0], other)
        _check_unique(srcs)
        for p, s in zip(paths, srcs, strict=True):
            carried = [n for n in SIDECARS if (s.root / n).exists()]
            if carried:
                warnings.append(
                    f"{p}: {', '.join(carried)} is not carried into the merge (it describes "
                    "one input's rooms); re-run split-rooms on the merged dataset"
                )
        order = srcs[0].table.column_names
        merged_in = tuple(
            MergeInput(
                path=str(p),
                name=s.card.name,
                rows=s.table.num_rows,
                sequences=tuple(_sequences(s.table)),
                fingerprint=s.fingerprint(),
                provenance=tuple(st.to_json() for st in s.card.provenance),
            )
            for p, s in zip(paths, srcs, strict=True)
        )
        card = _merged_card(final.name, srcs, warnings)
        w = stack.enter_context(open_writer(out, overwrite=overwrite, inputs=guarded))
        parts = []
        for s, info in zip(srcs, merged_in, strict=True):
            # From the folder that holds the files (an input may reference its parent's).
            held = s.image_roots().base or s.root
            if s.card.image_root is not None and not held.is_dir():
                raise InputError(s.image_roots().missing_base())
            _link_images(w, held, _image_rels(s), functools.partial(_missing, held), None)
            table = s.table.select([c for c in order if c in s.table.column_names])
            seq = table.column("sequence")
            if pa.types.is_dictionary(seq.type):
                seq = seq.cast(seq.type.value_type)
            for name in info.sequences:
                rows = table.filter(pc.equal(seq, name))
                parts.append(
                    write_part(w.tmp, name, rows, units=s.units, provenance=s.card.provenance)
                )
        report = MergeReport(
            output=Path(out),
            layout=layout,
            inputs=merged_in,
            frames=sum(i.rows for i in merged_in),
            images_linked=w.linked,
            images_copied=w.copied,
            warnings=tuple(warnings),
        )
        step = Step(
            step="merge",
            parameters={"inputs": [str(p) for p in paths], "layout": layout},
            inputs={str(p): i.fingerprint for p, i in zip(paths, merged_in, strict=True)},
            summary=report.to_json(),
        )
        w.finish_parts(card.with_step(step), parts, layout=layout)
    log.info("%s", report.summary())
    return report
