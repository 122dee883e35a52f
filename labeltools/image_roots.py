"""Where a dataset's images are: its own folder, a parent's (``image_root``), or named trees.

An ``image_path`` is one of three kinds (docs/formats.md, "Image roots"):

- relative (``images/run1/000001.png``): relative to the dataset's *image folder*, which
  is the dataset folder itself, or, when the card has ``image_root`` (a derived dataset
  that references its parent's images instead of linking them), that folder: a path
  relative to the dataset folder (``../raw``) or absolute. It always names the folder
  that holds the files, never an intermediate dataset that holds none.
- ``@NAME/rest`` (``@cold/freiburg/seq1/std_cam/a.jpeg``): relative to the named root
  ``NAME`` of the card's ``image_roots`` (``{"cold": "/data/COLD"}``), which a reader may
  override (``image_roots={"cold": "/mnt/COLD"}``, the environment variable
  ``LABELTOOLS_IMAGE_ROOT_COLD``, or ``--image-root cold=/mnt/COLD``).
- absolute: as it is.

:class:`ImageRoots` resolves them; :func:`derived_roots` gives the card fields of a dataset
derived from another, and :func:`link_images` hard-links (or copies) the images of a
derived dataset that is materialised.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.compute as pc

from labeltools._typing import PathLike
from labeltools.errors import InputError, ParameterError, SchemaError

if TYPE_CHECKING:
    from labeltools.card import Card
    from labeltools.dataset import DatasetWriter

__all__ = [
    "ENV_PREFIX",
    "ImageRoots",
    "check_root_name",
    "derived_card",
    "derived_roots",
    "image_inputs",
    "link_images",
    "parse_image_root_options",
    "root_reference",
    "to_named_paths",
    "used_root_names",
]

#: ``LABELTOOLS_IMAGE_ROOT_<NAME>`` (the name upper-cased) overrides the root ``NAME``.
ENV_PREFIX = "LABELTOOLS_IMAGE_ROOT_"
#: The prefix of an ``image_path`` relative to a named root.
NAMED = "@"
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
IMAGES_DIR = "images"


def check_root_name(name: object, *, where: str) -> str:
    """``name`` if it can name an image root (a letter, then letters, digits, ``_``)."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise ParameterError(
            f"{where}: image root name {name!r} is not a name such as 'cold' (a letter, then "
            "up to 63 letters, digits or '_')"
        )
    return name


def parse_image_root_options(values: Iterable[str]) -> dict[str, str]:
    """``--image-root NAME=PATH`` values as ``{NAME: PATH}``; a name given twice is refused."""
    out: dict[str, str] = {}
    for value in values:
        name, sep, path = value.partition("=")
        if not sep or not path:
            raise ParameterError(
                f"--image-root {value!r} is not NAME=PATH, e.g. --image-root cold=/data/COLD"
            )
        check_root_name(name, where="--image-root")
        if name.upper() in {n.upper() for n in out}:
            raise ParameterError(f"--image-root {name} is given twice; give each root once")
        out[name] = path
    return out


def _env_override(name: str) -> str | None:
    value = os.environ.get(ENV_PREFIX + name.upper())
    return value or None


@dataclass(frozen=True)
class ImageRoots:
    """How the ``image_path`` values of one dataset resolve (module doc)."""

    root: Path | None
    """The dataset folder (None: a dataset not on disk)."""
    card_path: str
    """The card, for messages."""
    image_root: str | None = None
    """The card's ``image_root`` (None: relative paths are relative to ``root``)."""
    card_named: Mapping[str, str] = field(default_factory=dict)
    """The card's ``image_roots``."""
    overrides: Mapping[str, str] = field(default_factory=dict)
    """Roots given by the reader (``read_dataset(..., image_roots=...)``)."""

    @classmethod
    def of(
        cls,
        root: Path | None,
        *,
        image_root: str | None,
        named: Mapping[str, str],
        overrides: Mapping[str, PathLike] | None = None,
    ) -> ImageRoots:
        card = str(root / "dataset.json") if root is not None else "the dataset's card"
        given = {str(k): os.fspath(v) for k, v in (overrides or {}).items()}
        for k in given:
            check_root_name(k, where="image_roots")
        return cls(root, card, image_root, dict(named), given)

    @property
    def base(self) -> Path | None:
        """The folder relative image paths resolve in (the dataset's, or its image_root)."""
        if self.image_root is None:
            return self.root
        p = Path(self.image_root)
        if p.is_absolute() or self.root is None:
            return p
        return (self.root / p).resolve()

    def named(self, name: str) -> tuple[Path, str]:
        """The path of root ``name`` and where it came from (argument, environment, card)."""
        if name in self.overrides:
            return Path(self.overrides[name]), "given by the reader"
        env = _env_override(name)
        if env is not None:
            return Path(env), f"from {ENV_PREFIX}{name.upper()}"
        if name in self.card_named:
            return Path(self.card_named[name]), f"from {self.card_path}"
        raise InputError(self._unknown(name))

    def effective_named(self) -> dict[str, str]:
        """Every root the card or the reader names, with the path this reader uses."""
        names = [*self.card_named, *(n for n in self.overrides if n not in self.card_named)]
        return {n: str(self.named(n)[0]) for n in names}

    def _unknown(self, name: str) -> str:
        known = ", ".join(sorted(self.card_named)) or "none"
        return (
            f"image root {name!r} is not defined by {self.card_path} (its image roots: "
            f"{known}); give its folder with --image-root {name}=PATH, "
            f"image_roots={{{name!r}: PATH}} or {ENV_PREFIX}{name.upper()}=PATH"
        )

    def resolve(self, rel: str) -> Path:
        """The file of one ``image_path``."""
        if rel.startswith(NAMED):
            name, _, rest = rel[1:].partition("/")
            return self.named(name)[0] / rest
        p = Path(rel)
        base = self.base
        if p.is_absolute() or base is None:
            return p
        return (base / p).resolve()

    def paths(self, rels: Iterable[str], *, resolve: bool = True) -> list[Path]:
        """The files of ``rels``, in order; ``resolve=False`` joins without resolving links."""
        base = self.base
        named: dict[str, Path] = {}
        out: list[Path] = []
        for rel in rels:
            if rel.startswith(NAMED):
                name, _, rest = rel[1:].partition("/")
                if name not in named:
                    named[name] = self.named(name)[0]
                out.append(named[name] / rest)
            elif base is None or os.path.isabs(rel):
                out.append(Path(rel))
            elif resolve:
                out.append((base / rel).resolve())
            else:
                out.append(base / rel)
        return out

    def check(self, paths: pa.Array | pa.ChunkedArray) -> None:
        """Refuse, in one line, a root that the rows ``paths`` need and that is not there."""
        if self.image_root is not None and bool(pc.any(_relative(paths)).as_py()):
            base = self.base
            if base is None or not base.is_dir():
                raise InputError(self.missing_base())
        for name in sorted(used_root_names(paths)):
            folder, how = self.named(name)
            if not folder.is_dir():
                raise InputError(
                    f"image root {name!r} ({folder}, {how}) is not a folder on this machine; "
                    f"mount it, or give its folder here with --image-root {name}=PATH "
                    f"(or {ENV_PREFIX}{name.upper()}=PATH, or read_dataset(..., "
                    f"image_roots={{{name!r}: PATH}}))"
                )

    def missing_base(self) -> str:
        return (
            f"the images of dataset {self.root} are in {self.base} (image_root "
            f"{self.image_root!r} of {self.card_path}), which is gone; restore that dataset "
            "there, or re-run the step that wrote this one with --materialize "
            "(materialize=True) so it holds its own images"
        )


def _relative(paths: pa.Array | pa.ChunkedArray) -> pa.Array | pa.ChunkedArray:
    """True where an image path is relative to the image folder (not absolute, not @NAME)."""
    return pc.invert(pc.or_(pc.starts_with(paths, "/"), pc.starts_with(paths, NAMED)))


def used_root_names(paths: pa.Array | pa.ChunkedArray) -> set[str]:
    """The root names ``@NAME/...`` paths use (vectorised; a quick byte check first)."""
    from labeltools.frames_arrow import bytes_hold

    if isinstance(paths, pa.Array):
        paths = pa.chunked_array([paths])
    if pa.types.is_dictionary(paths.type):
        paths = paths.cast(paths.type.value_type)
    if not bytes_hold(paths, (NAMED.encode(),)):
        return set()
    named = paths.filter(pc.starts_with(paths, NAMED))
    if not len(named):
        return set()
    heads = pc.unique(pc.list_element(pc.split_pattern(named, "/", max_splits=1), 0))
    return {str(h)[1:] for h in heads.to_pylist()}


def check_named_paths(
    paths: pa.ChunkedArray, frame_ids: pa.ChunkedArray, *, source: Path, names: Iterable[str]
) -> None:
    """Refuse an ``@NAME`` path that is malformed, names an unknown root or climbs out of it.

    ``names``: the roots the card or the reader defines. Vectorised: only rows that fail a
    check (or hold ``..``) are looked at one by one.
    """
    from labeltools.frames_arrow import bytes_hold, is_inside

    used = used_root_names(paths)
    if not used:
        return
    known = {*names, *(n for n in used if _env_override(n))}
    if pa.types.is_dictionary(paths.type):
        paths = paths.cast(paths.type.value_type)
    is_named = pc.starts_with(paths, NAMED)

    def refuse(mask: pa.ChunkedArray, why: Callable[[str], str | None]) -> None:
        for i in pc.indices_nonzero(mask.combine_chunks()).to_pylist():
            rel = str(paths[i].as_py())
            reason = why(rel)
            if reason is None:
                continue
            raise SchemaError(
                f"{source}: row {i} (frame {frame_ids[i].as_py()}) has image_path {rel!r}, "
                f"which {reason}; a path @NAME/PATH is relative to the root NAME of the "
                f"card's image_roots (defined: {', '.join(sorted(known)) or 'none'}); give a "
                "root with --image-root NAME=PATH or read_dataset(..., image_roots={NAME: PATH})"
            )

    well_formed = pc.match_substring_regex(paths, r"^@[A-Za-z][A-Za-z0-9_]{0,63}/[^/]")
    refuse(pc.and_(is_named, pc.invert(well_formed)), lambda _: "is not @NAME/PATH")
    unknown = sorted(used - known)
    if unknown:
        said = f"names the image root {unknown[0]!r}, which is not defined"
        refuse(pc.starts_with(paths, f"{NAMED}{unknown[0]}/"), lambda _: said)
    if bytes_hold(paths, (b"..",)):
        refuse(
            pc.and_(is_named, pc.match_substring(paths, "..")),
            lambda r: None if is_inside(r[1:].partition("/")[2]) else "climbs out of its root",
        )


def root_reference(target: Path, out: Path) -> str:
    """The card's ``image_root`` for ``out`` whose images are in ``target``.

    Relative (``../raw``) when ``target`` is beside ``out`` (the same parent folder), so
    the two can be moved together; absolute otherwise.
    """
    out_abs = Path(os.path.abspath(out))
    parent = out_abs.parent.resolve()
    target = target.resolve()
    if target.parent == parent:
        return f"../{target.name}"
    return str(target)


def derived_roots(
    roots: ImageRoots, paths: pa.Array | pa.ChunkedArray, out: Path, *, materialize: bool
) -> str | None:
    """The ``image_root`` of a dataset derived from one read with ``roots``.

    None when the output holds its own images (``materialize``), when no kept row has a
    relative image path, or for a dataset not on disk (its relative paths are kept as they
    are). Refuses (one line) when the folder that holds the images is gone.
    """
    base = roots.base
    if materialize or base is None or not bool(pc.any(_relative(paths)).as_py()):
        return None
    if roots.image_root is not None and not base.is_dir():
        raise InputError(roots.missing_base())
    return root_reference(base, out)


def derived_card(
    card: Card,
    roots: ImageRoots,
    paths: pa.Array | pa.ChunkedArray,
    out: Path,
    *,
    materialize: bool,
) -> tuple[Card, Path | None]:
    """The card of a dataset derived from one read with ``roots`` (its step appended), and
    the folder to hard-link its ``images/`` from (``materialize``; else None).

    By default the new card's ``image_root`` references the folder that holds the files
    (never an intermediate dataset); named roots are kept with the paths this reader uses.
    """
    ref = derived_roots(roots, paths, out, materialize=materialize)
    named = roots.effective_named() if (roots.card_named or roots.overrides) else {}
    new = dataclasses.replace(card, image_root=ref, image_roots=named)
    if not materialize or roots.root is None:
        return new, None
    base = roots.base
    if roots.image_root is not None and (base is None or not base.is_dir()):
        raise InputError(roots.missing_base())
    return new, base


def image_inputs(dataset: PathLike) -> list[Path]:
    """The image folder a dataset's card references (``image_root``), if any.

    Outputs must not replace it either (:func:`labeltools._io.check_inputs`). A card that
    cannot be read gives none: reading the dataset says what is wrong with it.
    """
    root = Path(dataset)
    try:
        doc = json.loads((root / "dataset.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    ref = doc.get("image_root") if isinstance(doc, dict) else None
    if not isinstance(ref, str) or not ref:
        return []
    p = Path(ref)
    return [p if p.is_absolute() else root / p]


def to_named_paths(
    paths: pa.Array, roots: Mapping[str, PathLike]
) -> tuple[pa.Array, dict[str, str]]:
    """Absolute ``paths`` under one of ``roots`` rewritten as ``@NAME/rest`` (importers).

    Returns the paths and the card's ``image_roots`` (each root resolved, absolute).

    Raises:
        ParameterError: a bad name, or a root that holds none of the images.
    """
    card: dict[str, str] = {}
    out = paths
    # Longest root first: a root inside another takes the paths under it.
    resolved = {
        check_root_name(n, where="image_roots"): Path(p).resolve() for n, p in roots.items()
    }
    for name, folder in sorted(resolved.items(), key=lambda kv: -len(str(kv[1]))):
        prefix = str(folder).rstrip(os.sep) + os.sep
        mask = pc.starts_with(out, prefix)
        if not bool(pc.any(mask).as_py()):
            first = str(paths[0].as_py()) if len(paths) else "(no images)"
            raise ParameterError(
                f"image root {name}={folder} holds none of the imported images (the first is "
                f"{first}); give the folder that holds the tree, e.g. its parent"
            )
        short = pc.replace_substring(out, prefix, f"{NAMED}{name}/", max_replacements=1)
        out = pc.if_else(mask, short, out)
        card[name] = str(folder)
    return out, card


def link_images(
    w: DatasetWriter,
    root: Path,
    paths: pa.Array | pa.ChunkedArray,
    missing: Callable[[str], str],
    progress: Callable[[int], None] | None,
) -> None:
    """Hard-link (or copy) every image under ``root/images/`` that ``paths`` name, once."""
    prefix = IMAGES_DIR + "/"
    # Frames may share an image (e.g. one image labelled twice): link it once. unique()
    # keeps the order of first appearance.
    rels: list[str] = pc.unique(paths.filter(pc.starts_with(paths, prefix))).to_pylist()
    if not rels:
        return
    names = [rel[len(prefix) :] for rel in rels]
    for name in names:
        # Only these can climb out of images/; _image_dst holds the message.
        if ".." in name or "\\" in name or not name.strip("./") or name[0] == "/":
            w._image_dst(name)
    dst_root = os.fspath(w.tmp / IMAGES_DIR)
    for d in sorted({os.path.dirname(name) for name in names}):
        w._ensure_dir(Path(dst_root, d) if d else Path(dst_root))
    src_root = os.fspath(root)
    link = os.link
    n = len(rels)
    for i, (rel, name) in enumerate(zip(rels, names, strict=True), 1):
        s, d = f"{src_root}/{rel}", f"{dst_root}/{name}"
        try:
            try:
                link(s, d)
                w.linked += 1
            except FileNotFoundError:
                raise
            except OSError:  # another filesystem, or no hard links: copy
                shutil.copy2(s, d)
                w.copied += 1
        except FileNotFoundError:
            raise InputError(missing(rel)) from None
        if progress is not None and (i % 1000 == 0 or i == n):
            progress(i % 1000 or 1000)  # click's bar takes increments
