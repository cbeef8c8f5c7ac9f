"""The raw NGSIM format: a file generated from real processed rows gives back the same merges."""


import numpy as np
import pandas as pd
import pytest

from safeopt.errors import DataError
from safeopt.merge.data import read_processed_csv
from safeopt.merge.raw import read_raw_csv
from tests.support.paths import DATA_DIR

RAW_COLS = ["Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y", "Global_X", "Global_Y",
            "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID", "Preceeding", "Following", "Space_Hdwy",
            "Time_Hdwy"]


def raw_rows(vid, frame, x, y, lane, *, length=15.0, width=6.0, vel=40.0, acc=0.0):
    n = len(frame)
    return pd.DataFrame({
        "Vehicle_ID": vid, "Frame_ID": frame, "Total_Frames": n, "Global_Time": 0.0, "Local_X": x, "Local_Y": y,
        "Global_X": 0.0, "Global_Y": 0.0, "v_Length": length, "v_Width": width, "v_Class": 2.0, "v_Vel": vel,
        "v_Acc": acc, "Lane_ID": lane, "Preceeding": 0.0, "Following": 0.0, "Space_Hdwy": 0.0, "Time_Hdwy": 0.0,
    })


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """A raw file holding one real merging vehicle of df1, its recorded front/back cars (one raw
    vehicle per frame and role, lengths varying), the row where it crossed into lane 5, plus two
    distractors: a lane-5 car far ahead and a ramp car that never merges."""
    proc = pd.read_csv(DATA_DIR / "df1.csv")
    vid = 4.0
    ego = proc[proc.Vehicle_ID == vid].reset_index(drop=True)
    parts = [ego[RAW_COLS]]
    last = ego.iloc[-1]
    after = ego[RAW_COLS].iloc[[-1]].copy()
    after["Frame_ID"] = last.Frame_ID + 1
    after["Local_X"] = 57.0
    after["Lane_ID"] = 5.0
    parts.append(after)
    rng = np.random.default_rng(0)
    lengths = {}
    for k, row in ego.iterrows():
        fl = float(rng.uniform(12, 20))
        lengths[k] = fl
        if not (row.front_pos_X == 55.0 and row.front_pos_Y == 1383.0):
            parts.append(raw_rows(10_000 + k, [row.Frame_ID], [row.front_pos_X], [row.front_pos_Y + fl], [5.0],
                                  length=fl, width=7.0, vel=row.front_vel, acc=row.front_acc))
        parts.append(raw_rows(20_000 + k, [row.Frame_ID], [row.yielding_pos_X], [row.yielding_pos_Y], [5.0],
                              length=14.0, width=5.5, vel=row.yielding_vel, acc=row.yielding_acc))
    frames = ego.Frame_ID.to_numpy()
    parts.append(raw_rows(30_000, frames, np.full(len(frames), 30.0), np.full(len(frames), 900.0), 3.0))
    parts.append(raw_rows(30_001, frames, np.full(len(frames), 66.0), np.linspace(300, 400, len(frames)), 7.0))
    raw = pd.concat(parts, ignore_index=True).sort_values(["Vehicle_ID", "Frame_ID"])
    path = tmp_path_factory.mktemp("raw") / "trajectories-test.csv"
    raw.to_csv(path, index=False)
    sub = tmp_path_factory.mktemp("proc") / "df1.csv"
    proc[proc.Vehicle_ID == vid].to_csv(sub, index=False)
    return path, read_processed_csv(sub)[0], lengths


def test_raw_path_recovers_the_processed_merge(generated):
    path, expected, lengths = generated
    got = read_raw_csv(path)
    assert [m.vehicle_id for m in got] == [expected.vehicle_id]  # the distractors are not merges
    m = got[0]
    assert m.merge_id == "trajectories-test:4" and m.n_frames == expected.n_frames
    for name in ("x", "y", "vel", "front_x", "front_rear_y", "front_vel", "front_present", "back_x", "back_y",
                 "back_vel", "back_present", "back_acc", "leader_y", "leader_present"):
        np.testing.assert_allclose(getattr(m, name), getattr(expected, name), err_msg=name)
    # the raw format carries the real sizes of the front/back cars
    np.testing.assert_allclose(m.front_length[m.front_present],
                               [lengths[k] for k in np.flatnonzero(m.front_present)])
    assert np.all(m.back_width == 5.5)


def test_raw_format_errors(tmp_path, generated):
    path, _, _ = generated
    df = pd.read_csv(path)
    df.drop(columns="Lane_ID").to_csv(tmp_path / "a.csv", index=False)
    with pytest.raises(DataError, match=r"a.csv: missing column\(s\) Lane_ID"):
        read_raw_csv(tmp_path / "a.csv")
    df.rename(columns={"Preceeding": "Preceding", "v_Length": "v_length"}).to_csv(tmp_path / "b.csv", index=False)
    assert len(read_raw_csv(tmp_path / "b.csv")) == 1  # the other public spellings are accepted
    with pytest.raises(DataError, match="no such file"):
        read_raw_csv(tmp_path / "none.csv")
    df[df.Lane_ID != 7].to_csv(tmp_path / "c.csv", index=False)
    assert read_raw_csv(tmp_path / "c.csv") == []
