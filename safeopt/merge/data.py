"""Loading the 280 NGSIM US-101 on-ramp merges (processed files, or the full public NGSIM format).

Units are NGSIM's: feet, ft/s, ft/s^2, frames of 0.1 s. One :class:`Merge` per (file, Vehicle_ID):
the ego's per-frame states and its per-frame front and back vehicles in the target lane (lane 5),
plus the vehicle ahead in its own lane (NGSIM's ``Preceeding``/``Space_Hdwy``).

Where the data comes from (:func:`~safeopt.merge.sources.locate_data`, re-exported here): a path
argument, else the ``SAFEOPT_DATA`` environment variable, else the user cache
(``~/.cache/safeopt/us101-merges``, created by ``safeopt data fetch``), else
``../shared/ngsim/us101-merges`` beside the checkout or the working folder, else a
:class:`~safeopt.errors.DataError` saying how to get it.

Missing frames (13 of the 280 vehicles): in the processed files a merging vehicle's rows stop when
its Local_X drops below 57.15 ft, so a hole in its frames means it crossed into lane 5 there and
drifted back out later (every hole is in lane 5 or at its edge). The merge is complete at the first
hole: :func:`read_processed_csv` keeps the rows before it and drops the rest (counted in
``Merge.dropped_rows``). Every kept step is therefore a one-frame step.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd

from safeopt.errors import DataError
from safeopt.merge.sources import (
    CHECKSUMS,
    HOW_TO_GET,
    PROCESSED_FILES,
    SOURCES,
    cache_dir,
    data_candidates,
    data_checksums,
    default_fallbacks,
    fetch_data,
    locate_data,
    locate_data_source,
    sha256,
    verify_checksums,
)

__all__ = [
    "MERGE_X_FT",
    "GORE_Y_FT",
    "DEFAULT_OTHER_LENGTH_FT",
    "DEFAULT_OTHER_WIDTH_FT",
    "PROCESSED_FILES",
    "CHECKSUMS",
    "Merge",
    "locate_data",
    "locate_data_source",
    "data_candidates",
    "default_fallbacks",
    "cache_dir",
    "sha256",
    "data_checksums",
    "verify_checksums",
    "read_processed_csv",
    "read_merging_ids",
    "load_merges",
    "SOURCES",
    "HOW_TO_GET",
    "fetch_data",
]

#: A merge is complete when the ego's front centre is left of this Local_X (inside lane 5), ft.
MERGE_X_FT = 57.15
#: The Cahuenga off-ramp gore: a merge must complete before the ego's front reaches it, ft.
GORE_Y_FT = 1344.5
#: Length and width of a vehicle whose size no record measures (the front/back/leader records carry
#: no size), ft. The rule: the median of the sizes the data does measure, for the same kind of vehicle
#: where it can. Lengths: front/back pairs measure 104 of the 679 target-lane tracks
#: (:mod:`safeopt.merge.world.tracks`), median 15.0 ft (the 280 merging cars' own rows: 14.5 ft).
#: Widths: no record of a target-lane car measures one (a pair gives a length only), so the only
#: measured widths are the 280 merging cars' own rows (``v_Width``, one median per car): median
#: 6.4 ft (quartiles 5.5 and 6.9 ft, 275 of them cars, ``v_Class`` 2, median 6.4 ft too).
#: ``tests/merge/test_data.py`` recomputes both medians from the shared data.
DEFAULT_OTHER_LENGTH_FT = 15.0
DEFAULT_OTHER_WIDTH_FT = 6.4
#: Lane 5's centre, ft: the median lateral position (Local_X) of the target-lane records of the 280
#: merges (yielding cars 52.83 ft, front cars 52.66 ft; ``tests/merge/test_data.py`` recomputes it).
#: With 12 ft lanes around it, lane 5 is 46.7-58.7 ft and the auxiliary lane 58.7-70.7 ft (the merging
#: cars' own rows have their median at 64.0 ft); :mod:`safeopt.merge.world.traffic` builds the lane
#: grid on it.
LANE5_CENTRE_FT = 52.7
#: Placeholders the processed files use where no front / back vehicle was recorded (x, y).
FRONT_PLACEHOLDER = (55.0, 1383.0)
BACK_PLACEHOLDER = (55.0, 200.0)

#: Columns :func:`read_processed_csv` needs.
PROCESSED_COLUMNS: tuple[str, ...] = (
    "Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc",
    "Lane_ID", "Preceeding", "Space_Hdwy", "yielding_pos_X", "yielding_pos_Y", "yielding_vel",
    "yielding_acc", "front_pos_X", "front_pos_Y", "front_vel", "front_acc", "front_gap",
)

@dataclass(frozen=True, eq=False)
class Merge:
    """One recorded merge: every field is a (T,) array over its consecutive frames unless noted.

    Ego: ``x``, ``y`` (front centre, ft), ``vel`` (ft/s), ``acc`` (ft/s^2), ``lane`` (int: 7 ramp,
    6 auxiliary, 5 target), scalars ``length``, ``width`` (ft) and ``v_class``.
    Front vehicle in the target lane: ``front_x``, ``front_rear_y`` (its REAR, ft), ``front_vel``,
    ``front_length``, ``front_width``, ``front_present`` (False on placeholder rows).
    Back vehicle: ``back_x``, ``back_y`` (its FRONT), ``back_vel``, ``back_length``, ``back_width``,
    ``back_present``; ``front_acc``, ``back_acc`` (ft/s^2, as recorded). Own-lane leader:
    ``leader_id`` (0 = none), ``leader_y`` (its front, ``y + Space_Hdwy``), ``leader_present``.
    Own-lane follower: ``follower_id`` (NGSIM's ``Following``, 0 = none; None where the table has no
    such column). ``frame``: NGSIM Frame_ID, consecutive.
    The last row is the ego's last frame before its Local_X drops below 57.15 ft.
    """

    merge_id: str
    source: str
    vehicle_id: int
    frame: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    lane: np.ndarray
    length: float
    width: float
    v_class: int
    front_x: np.ndarray
    front_rear_y: np.ndarray
    front_vel: np.ndarray
    front_length: np.ndarray
    front_width: np.ndarray
    front_present: np.ndarray
    back_x: np.ndarray
    back_y: np.ndarray
    back_vel: np.ndarray
    back_length: np.ndarray
    back_width: np.ndarray
    back_present: np.ndarray
    front_acc: np.ndarray
    back_acc: np.ndarray
    leader_id: np.ndarray
    leader_y: np.ndarray
    leader_present: np.ndarray
    dropped_rows: int = 0
    follower_id: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = np.asarray(self.frame).shape[0] if np.ndim(self.frame) == 1 else -1
        if T < 1:
            raise DataError(f"Merge {self.merge_id}: frame must be a non-empty 1-D array")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray) and value.shape != (T,):
                raise DataError(f"Merge {self.merge_id}: {f.name} has shape {value.shape}, expected ({T},)")
            if isinstance(value, np.ndarray) and value.dtype.kind == "f" and not np.all(np.isfinite(value)):
                i = int(np.flatnonzero(~np.isfinite(value))[0])
                raise DataError(f"Merge {self.merge_id}: {f.name}[{i}] is {value[i]}; every value must be finite")
        for name in ("length", "width"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise DataError(f"Merge {self.merge_id}: {name} must be a positive finite number of feet, "
                                f"got {getattr(self, name)}")

    @property
    def n_frames(self) -> int:
        """Number of recorded frames T."""
        return int(self.frame.shape[0])

    def displacements(self) -> np.ndarray:
        """(T-1, 2) the human's per-frame displacements (step_x, step_y), ft/frame (the BC targets)."""
        return np.stack([np.diff(self.x), np.diff(self.y)], axis=1)


# ----------------------------------------------------------------------------------------------
# validation


def _line(i: int) -> str:
    return f"row {i} (line {i + 2})"


def validate_frame_table(df: pd.DataFrame, source: str, columns: Sequence[str]) -> None:
    """Check columns, NaN, units, duplicate rows and per-vehicle frame order of an NGSIM table.

    Rows are counted from 0 over the data rows (line = row + 2 with the header). A table without
    rows, or with an infinite value, is refused like one with a NaN.

    Raises
    ------
    DataError
        Naming the file, row and column of the first problem.
    """
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DataError(f"{source}: missing column(s) {', '.join(missing)} (needed: {', '.join(columns)})")
    if len(df) == 0:
        raise DataError(f"{source}: no data rows (the file holds only its header); the file is truncated or "
                        "empty: get it again (`safeopt data fetch` for the processed files)")
    values = df[list(columns)]
    non_numeric = [c for c in columns if not pd.api.types.is_numeric_dtype(values[c])]
    if non_numeric:
        c = non_numeric[0]
        bad = pd.to_numeric(values[c], errors="coerce").isna() & values[c].notna()
        i = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
        raise DataError(f"{source}: {_line(i)}, column {c}: not a number ({values[c].iloc[i]!r})")
    nan = values.isna().to_numpy()
    if nan.any():
        i, j = np.argwhere(nan)[0]
        raise DataError(f"{source}: {_line(int(i))}, column {columns[j]}: missing value (NaN)")
    infinite = ~np.isfinite(values.to_numpy(float))
    if infinite.any():
        i, j = np.argwhere(infinite)[0]
        raise DataError(f"{source}: {_line(int(i))}, column {columns[j]}: infinite value "
                        f"({values.iloc[int(i), int(j)]}); every value must be a finite number")
    # units: NGSIM vehicles are 8.5-25 ft long here (median 14.5 ft); in metres the median would be
    # ~4.4, which no file in feet can reach.
    length = values["v_Length"].to_numpy(float)
    if np.median(length) < 8.0:
        i = int(np.argmin(length))
        raise DataError(
            f"{source}: {_line(i)}, column v_Length: values look like metres, not feet (median "
            f"{np.median(length):.2f}; NGSIM cars are 10-25 ft long); convert every position, length, "
            "speed and acceleration to NGSIM's feet (x 3.2808)"
        )
    vid = values["Vehicle_ID"].to_numpy()
    frame = values["Frame_ID"].to_numpy()
    dup = pd.DataFrame({"v": vid, "f": frame}).duplicated().to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise DataError(
            f"{source}: {_line(i)}, column Frame_ID: duplicate row for Vehicle_ID {vid[i]:g}, "
            f"Frame_ID {frame[i]:g} (each vehicle has one row per frame)"
        )
    same = vid[1:] == vid[:-1]
    back = same & (np.diff(frame) <= 0)
    if back.any():
        i = int(np.flatnonzero(back)[0]) + 1
        raise DataError(
            f"{source}: {_line(i)}, column Frame_ID: frames of Vehicle_ID {vid[i]:g} are not increasing "
            f"({frame[i - 1]:g} then {frame[i]:g}); sort each vehicle's rows by Frame_ID"
        )


# ----------------------------------------------------------------------------------------------
# the processed files


def _first_run(frames: np.ndarray) -> int:
    """Length of the leading run of consecutive frames."""
    holes = np.flatnonzero(np.diff(frames) != 1)
    return int(holes[0]) + 1 if holes.size else int(frames.shape[0])


def merges_from_table(
    df: pd.DataFrame,
    source: str,
    *,
    front_length: np.ndarray | None = None,
    front_width: np.ndarray | None = None,
    back_length: np.ndarray | None = None,
    back_width: np.ndarray | None = None,
) -> list[Merge]:
    """Group a validated processed-format table into one :class:`Merge` per Vehicle_ID.

    Optional (rows,) arrays give the front/back vehicles' real sizes (the raw-format path knows
    them); otherwise :data:`DEFAULT_OTHER_LENGTH_FT` / :data:`DEFAULT_OTHER_WIDTH_FT` stand in.
    """
    n_rows = len(df)
    sizes = {
        "front_length": front_length, "front_width": front_width,
        "back_length": back_length, "back_width": back_width,
    }
    for key, default in (("front_length", DEFAULT_OTHER_LENGTH_FT), ("front_width", DEFAULT_OTHER_WIDTH_FT),
                         ("back_length", DEFAULT_OTHER_LENGTH_FT), ("back_width", DEFAULT_OTHER_WIDTH_FT)):
        sizes[key] = np.full(n_rows, default) if sizes[key] is None else np.asarray(sizes[key], float)
    col = {c: df[c].to_numpy(float) for c in PROCESSED_COLUMNS}
    following = df["Following"].to_numpy(float) if "Following" in df.columns else None
    vid = col["Vehicle_ID"].astype(np.int64)
    stem = Path(source).stem
    # one vehicle's rows are contiguous in the files; group stably anyway
    order = np.argsort(vid, kind="stable")
    starts = np.flatnonzero(np.r_[True, vid[order][1:] != vid[order][:-1]])
    ends = np.r_[starts[1:], n_rows]
    merges = []
    for s, e in zip(starts, ends):
        rows = order[s:e]
        rows = rows[np.argsort(col["Frame_ID"][rows], kind="stable")]
        keep = _first_run(col["Frame_ID"][rows].astype(np.int64))
        dropped = rows.shape[0] - keep
        r = rows[:keep]
        front_present = ~(np.isclose(col["front_pos_X"][r], FRONT_PLACEHOLDER[0])
                          & np.isclose(col["front_pos_Y"][r], FRONT_PLACEHOLDER[1]))
        back_present = ~(np.isclose(col["yielding_pos_X"][r], BACK_PLACEHOLDER[0])
                         & np.isclose(col["yielding_pos_Y"][r], BACK_PLACEHOLDER[1]))
        leader_id = col["Preceeding"][r].astype(np.int64)
        hdwy = col["Space_Hdwy"][r]
        v = int(vid[r[0]])
        merges.append(
            Merge(
                merge_id=f"{stem}:{v}",
                source=Path(source).name,
                vehicle_id=v,
                frame=col["Frame_ID"][r].astype(np.int64),
                x=col["Local_X"][r],
                y=col["Local_Y"][r],
                vel=col["v_Vel"][r],
                acc=col["v_Acc"][r],
                lane=col["Lane_ID"][r].astype(np.int64),
                length=float(np.median(col["v_Length"][r])),
                width=float(np.median(col["v_Width"][r])),
                v_class=int(col["v_Class"][r[0]]),
                front_x=col["front_pos_X"][r],
                front_rear_y=col["front_pos_Y"][r],
                front_vel=col["front_vel"][r],
                front_length=sizes["front_length"][r],
                front_width=sizes["front_width"][r],
                front_present=front_present,
                back_x=col["yielding_pos_X"][r],
                back_y=col["yielding_pos_Y"][r],
                back_vel=col["yielding_vel"][r],
                back_length=sizes["back_length"][r],
                back_width=sizes["back_width"][r],
                back_present=back_present,
                front_acc=col["front_acc"][r],
                back_acc=col["yielding_acc"][r],
                leader_id=leader_id,
                leader_y=col["Local_Y"][r] + hdwy,
                leader_present=(leader_id > 0) & (hdwy > 0),
                dropped_rows=int(dropped),
                follower_id=following[r].astype(np.int64) if following is not None else None,
            )
        )
    return merges


def read_csv_file(path: Path, *, missing_hint: str) -> pd.DataFrame:
    """``pandas.read_csv`` of ``path`` with a :class:`DataError` for a missing or unreadable file.

    ``missing_hint`` follows "no such file;" in the message (how to get the file).
    """
    if not path.is_file():
        raise DataError(f"{path}: no such file; {missing_hint}")
    try:
        return pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a readable CSV file ({exc})") from exc
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from exc


def read_merging_ids(path: str | os.PathLike) -> set[int]:
    """The Vehicle_IDs of a ``merging_*.mat`` file (MATLAB v5, variable ``merging``, 1 x n integers).

    Raises
    ------
    DataError
        If the file is not a readable MATLAB file, lacks the variable ``merging``, or its values are
        not finite integers.
    """
    from scipy.io import loadmat

    path = Path(path)
    try:
        content = loadmat(path)
    # scipy's reader fails on damaged files with IndexError, OSError, zlib.error, MatReadError, ...:
    # every one of them means the same thing here
    except Exception as exc:
        raise DataError(f"{path}: not a readable MATLAB .mat file ({type(exc).__name__}: {exc}); the file is "
                        "corrupt: delete it and run `safeopt data fetch`") from exc
    if "merging" not in content:
        names = sorted(k for k in content if not k.startswith("__"))
        raise DataError(f"{path}: no variable 'merging' (it holds {names or 'no variables'}); expected the "
                        "1 x n Vehicle_IDs of the merging vehicles")
    ids = np.asarray(content["merging"])
    if ids.dtype.kind not in "iuf" or not np.all(np.isfinite(ids)) or np.any(ids != np.round(ids)):
        raise DataError(f"{path}: variable 'merging' must hold integer Vehicle_IDs, got {ids.dtype} "
                        f"values {ids.ravel()[:5].tolist()}")
    return set(ids.ravel().astype(np.int64).tolist())


def read_processed_csv(path: str | os.PathLike) -> list[Merge]:
    """Read and validate one processed file (``df1.csv`` ...) into its merges (sorted by Vehicle_ID).

    Raises
    ------
    DataError
        If the file is missing or unreadable, lacks a column, has a NaN, a duplicate or out-of-order
        frame, or is in metres (the message names the file, row and column).
    """
    path = Path(path)
    df = read_csv_file(path, missing_hint=HOW_TO_GET)
    validate_frame_table(df, str(path), PROCESSED_COLUMNS)
    return merges_from_table(df, str(path))


def load_merges(path: str | os.PathLike | None = None, *, verify: bool = True,
                extra: Sequence[Path] | None = None) -> list[Merge]:
    """All 280 merges of the three processed files, in file then Vehicle_ID order.

    ``path``: the data folder (see :func:`locate_data` for the lookup when None; ``extra``: its last
    resorts, None for the default ones). ``verify``: check
    the files' sha256 against :data:`CHECKSUMS` first (a file that fails is never used). The
    Vehicle_IDs are cross-checked against the ``merging_*.mat`` lists where those are present.
    """
    folder = locate_data(path, extra=extra)
    if verify:
        verify_checksums(folder)
    merges: list[Merge] = []
    for csv_name, _, mat_name in PROCESSED_FILES:
        found = read_processed_csv(folder / csv_name)
        mat = folder / mat_name
        if mat.is_file():
            ids = read_merging_ids(mat)
            have = {m.vehicle_id for m in found}
            if ids != have:
                raise DataError(
                    f"{folder / csv_name}: its Vehicle_IDs differ from {mat_name} "
                    f"(only in csv: {sorted(have - ids)[:5]}, only in mat: {sorted(ids - have)[:5]})"
                )
        merges.extend(found)
    return merges
