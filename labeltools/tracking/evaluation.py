"""Accuracy of tracked (or synced) poses against ground truth, e.g. a synthetic session's."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from labeltools._typing import FloatArray
from labeltools.errors import ParameterError
from labeltools.geometry import angle_diff

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["evaluate"]


def evaluate(
    poses: pd.DataFrame, truth: pd.DataFrame, *, on: str | tuple[str, str] | None = None
) -> dict[str, float]:
    """Accuracy of poses against ground truth (e.g. a synthetic session's truth).

    Rows are matched on ``on`` (a column of both, or ``(poses_column, truth_column)``),
    by default on ``frame_index`` when both tables have it, else on ``timestamp_ns``. For
    a synced dataset against ``onboard_truth.parquet``:
    ``evaluate(ds.frames, onboard_truth, on=("timestamp_ns", "onboard_timestamp_ns"))``.
    Errors are over ``tracked`` rows (all finite rows when there is no ``status``
    column); interpolated rows are reported separately. Poses of several robots (a
    ``robot`` column) are evaluated one robot at a time.

    Raises:
        ParameterError: poses of several robots against a truth without a ``robot`` column.

    Returns:
        A dict with ``n_frames, n_tracked, tracked_pct, pos_err_median, pos_err_p95,
        pos_err_max, yaw_err_median_deg, yaw_err_p95_deg, interp_pos_err_median`` (positions
        in the poses' units).
    """
    if "robot" in poses.columns and "robot" not in truth.columns and poses["robot"].nunique() > 1:
        ids = sorted(int(i) for i in poses["robot"].unique())
        raise ParameterError(
            f"poses of {len(ids)} robots ({ids}) against one truth: evaluate one robot's "
            f"poses, e.g. poses[poses.robot == {ids[0]}]"
        )
    if on is None:
        both = "frame_index" in poses.columns and "frame_index" in truth.columns
        on = "frame_index" if both else "timestamp_ns"
    left, right = (on, on) if isinstance(on, str) else on
    t = truth[[right, "x", "y", "yaw"]].rename(
        columns={right: "_key", "x": "tx", "y": "ty", "yaw": "tyaw"}
    )
    m = poses.rename(columns={left: "_key"}).merge(t, on="_key", how="inner")
    status = (
        m["status"].astype(str)
        if "status" in m.columns
        else np.where(np.isfinite(m["x"]), "tracked", "lost")
    )
    status = np.asarray(status)
    pos = np.hypot(m["x"].to_numpy() - m["tx"].to_numpy(), m["y"].to_numpy() - m["ty"].to_numpy())
    yaw = np.degrees(np.abs(angle_diff(m["yaw"].to_numpy(), m["tyaw"].to_numpy())))
    tr = status == "tracked"
    it = status == "interpolated"

    def q(a: FloatArray, p: float) -> float:
        return float(np.percentile(a, p)) if len(a) else math.nan

    return {
        "n_frames": float(len(m)),
        "n_tracked": float(tr.sum()),
        "tracked_pct": 100.0 * float(tr.mean()) if len(m) else math.nan,
        "pos_err_median": q(pos[tr], 50),
        "pos_err_p95": q(pos[tr], 95),
        "pos_err_max": float(pos[tr].max()) if tr.any() else math.nan,
        "yaw_err_median_deg": q(yaw[tr], 50),
        "yaw_err_p95_deg": q(yaw[tr], 95),
        "interp_pos_err_median": q(pos[it], 50),
    }
