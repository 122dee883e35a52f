"""``labeltools split-rooms``: split rooms into zones by spectral clustering."""

from __future__ import annotations

from functools import partial
from typing import Any

import click

from labeltools.cli._common import (
    choice_option,
    derived_dataset_options,
    field_option,
    finite,
    options_of,
    progress,
    report_done,
)
from labeltools.zones import DEFAULT_FEATURES, ZoneOptions

#: The command's defaults are the library's (one place to change them).
_DEFAULTS = ZoneOptions()
#: An option whose default is the ZoneOptions field it sets.
_zone_option = partial(field_option, _DEFAULTS)


def _check_k_min(ctx: click.Context, param: click.Parameter, value: int) -> int:
    if value < 2:
        raise click.BadParameter(
            f"{value} is too small: k-min must be at least 2 (one zone is the room itself)"
        )
    return value


def _parse_rooms(value: str) -> list[str] | None:
    if value.strip() == "all":
        return None
    rooms = [r.strip() for r in value.split(",") if r.strip()]
    if not rooms:
        raise click.BadParameter("give room names separated by commas, or 'all'")
    return rooms


@click.command("split-rooms")
@click.argument("dataset", type=click.Path())
@derived_dataset_options
@click.option(
    "--rooms",
    default="all",
    show_default=True,
    metavar="R1,R2|all|discover",
    help="Rooms to split (the `room` column); the others keep their zones. Without a room "
    "column the whole dataset is one room, unless `discover`: find the rooms first, "
    "splitting the visited floor at its narrow passages (doors), then zone each "
    "(docs/zones.md).",
)
@_zone_option(
    "--k-min",
    type=int,
    callback=_check_k_min,
    help="Fewest zones tried per room (>= 2).",
)
@_zone_option("--k-max", type=int, help="Most zones tried per room (>= --k-min).")
@choice_option(
    "--axis",
    choices=["none", "auto", "x", "y"],
    default=_DEFAULTS.axis or "none",
    help="none: zone = cluster. auto (principal axis), x, y: cut the room into k slabs "
    "along the axis at the boundaries between clusters, so every zone is an interval.",
)
@choice_option(
    "--features",
    choices=["xy", "xyyaw"],
    default=DEFAULT_FEATURES,
    help="Cluster on position, or on position and heading.",
)
@_zone_option(
    "--neighbors",
    field="n_neighbors",
    type=click.IntRange(min=1),
    help="Neighbours per landmark cell in the affinity graph.",
)
@_zone_option(
    "--sample",
    type=click.IntRange(min=2),
    help="Frames the silhouette is scored on (seeded, the same for every k).",
)
@_zone_option(
    "--seed",
    type=int,
    help="Seed of k-means, the eigen-solver start vector and the sample.",
)
@_zone_option(
    "--cell",
    type=finite(min=0, min_open=True),
    show_default=False,
    help="Side of the landmark grid the clustering runs on, in the dataset's unit "
    "[default: 0.15 m, i.e. 150 in a dataset in mm] (thin --cell is its density cell, not this).",
)
@_zone_option(
    "--yaw-scale",
    type=finite(min=0, min_open=True),
    show_default=False,
    help="With --features xyyaw: length one radian of heading counts as [default: 1 m].",
)
@_zone_option(
    "--max-representatives",
    type=click.IntRange(min=2),
    help="Cap on landmark cells per room (larger cells are used above it).",
)
@_zone_option(
    "--prefer-fewer",
    type=finite(min=0),
    show_default=False,
    metavar="EPS",
    help="Choose the fewest zones whose silhouette is within EPS of the best "
    "(silhouette curves of plain rooms are often flat).",
)
@_zone_option(
    "--min-zone-frames",
    type=click.IntRange(min=0),
    help="Only choose a k whose every zone has at least this many frames.",
)
def split_rooms(
    *,
    dataset: str,
    output: str,
    overwrite: bool,
    materialize: bool,
    image_roots: dict[str, str],
    rooms: str,
    k_min: int,
    k_max: int,
    axis: str,
    features: str,
    neighbors: int,
    **params: Any,
) -> None:
    """Split every room of DATASET into zones; write the `zone` column and zones.json.

    Per room, the positions are clustered for every k in [k-min, k-max] (spectral
    clustering of 0.15 m landmark cells, so it scales to millions of frames), each k is
    scored with the silhouette coefficient, and the best k is kept. Zones are numbered
    0..k-1 along the room's main axis. The whole silhouette curve of every room is
    printed and saved in OUT/zones.json. The output references the input's images unless
    --materialize.

    \b
    Example:
      labeltools split-rooms thinned/ --k-min 2 --k-max 8 -o zoned/
      labeltools split-rooms cold/ --rooms CR-A,1PO-A --axis auto --prefer-fewer 0.02 -o zoned/
    """
    from typing import cast

    from labeltools.dataset import read_dataset
    from labeltools.errors import InputError
    from labeltools.zones import Axis, Features, select_rooms
    from labeltools.zones import split_rooms as run

    if k_max < k_min:
        raise click.BadParameter(
            f"--k-max {k_max} is smaller than --k-min {k_min}", param_hint="'--k-max'"
        )
    options = options_of(
        ZoneOptions,
        params,
        k_range=(k_min, k_max),
        axis=None if axis == "none" else cast(Axis, axis),
        n_neighbors=neighbors,
    )
    discover = rooms.strip() == "discover"
    wanted = None if discover else _parse_rooms(rooms)
    src = read_dataset(dataset, image_roots=image_roots)
    # Resolve the rooms first, so a typo fails before any work (with the list of rooms);
    # discovered rooms are not known before the discovery.
    n_rooms: int | None = None
    if not discover:
        try:
            n_rooms = len(select_rooms(src.frames, wanted))
        except InputError as exc:
            raise InputError(f"{dataset}: {exc}") from exc
    with progress(n_rooms, "split-rooms") as update:
        report = run(
            src,
            output,
            rooms=wanted,
            features=cast(Features, features),
            options=options,
            discover=discover,
            overwrite=overwrite,
            progress=update,
            materialize=materialize,
        )
    report_done(report, wrote=output)
