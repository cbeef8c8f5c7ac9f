"""Loading the 280 real merges, the data lookup, checksums and every DataError of the loader."""

import shutil

import numpy as np
import pandas as pd
import pytest

from safeopt.errors import DataError
from safeopt.merge.data import (
    DEFAULT_OTHER_LENGTH_FT,
    DEFAULT_OTHER_WIDTH_FT,
    LANE5_CENTRE_FT,
    MERGE_X_FT,
    load_merges,
    locate_data,
    read_processed_csv,
    verify_checksums,
)
from safeopt.merge.world.tracks import KIND_LANE5, build_tracks
from tests.support.paths import DATA_DIR

#: The real data, beside the clone (../shared, as in CI); never copied into the repository.


@pytest.fixture(scope="module")
def merges():
    # no skip: a missing data folder must fail loudly (DataError naming where to get it)
    return load_merges(DATA_DIR)


def test_all_280_merges_load_with_one_frame_steps(merges):
    assert len(merges) == 280
    by_file = pd.Series([m.source for m in merges]).value_counts().to_dict()
    assert by_file == {"df1.csv": 116, "df2.csv": 79, "df3.csv": 85}
    assert len({m.merge_id for m in merges}) == 280
    for m in merges:
        assert np.all(np.diff(m.frame) == 1)
        assert np.all(m.x > MERGE_X_FT)
        assert m.lane[0] == 7
        assert m.displacements().shape == (m.n_frames - 1, 2)
    # the 13 vehicles with missing frames are cut at their first hole (they reached lane 5 there)
    cut = [m for m in merges if m.dropped_rows > 0]
    assert len(cut) == 13
    assert max(np.abs(m.displacements()[:, 1]).max() for m in merges) < 12.0
    # 99 placeholder rows stand for "no front vehicle recorded"
    assert sum(int((~m.front_present).sum()) for m in merges) == 99
    assert all(m.front_rear_y[~m.front_present].tolist() == [1383.0] * int((~m.front_present).sum())
               for m in merges)


def test_default_sizes_are_the_medians_of_the_measured_ones(merges):
    # the rule of data.DEFAULT_OTHER_*: the median of what the data measures, the same kind of vehicle
    # where it can (widths: only the merging cars' own rows measure any)
    widths = np.array([m.width for m in merges])
    assert np.median(widths) == pytest.approx(DEFAULT_OTHER_WIDTH_FT)
    t = build_tracks(merges)
    measured = (t.kind == KIND_LANE5) & t.length_measured
    assert measured.sum() == 104
    assert np.median(t.length[measured]) == pytest.approx(DEFAULT_OTHER_LENGTH_FT)
    assert np.all(t.width[t.kind == KIND_LANE5] == DEFAULT_OTHER_WIDTH_FT)


def test_leader_comes_from_space_headway(merges):
    m = next(m for m in merges if m.leader_present.any())
    raw = pd.read_csv(DATA_DIR / m.source)
    rows = raw[raw.Vehicle_ID == m.vehicle_id].iloc[: m.n_frames]
    np.testing.assert_allclose(m.leader_y, rows.Local_Y + rows.Space_Hdwy)
    np.testing.assert_array_equal(m.leader_present, (rows.Preceeding > 0) & (rows.Space_Hdwy > 0))


def test_locate_data_order(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("SAFEOPT_DATA", raising=False)
    with pytest.raises(DataError, match="safeopt data fetch"):
        locate_data(extra=())
    assert locate_data(extra=[DATA_DIR.parent]) == DATA_DIR  # a parent holding us101-merges/ counts
    assert locate_data() == DATA_DIR  # the default fallback: ../shared beside the checkout
    monkeypatch.setenv("SAFEOPT_DATA", str(DATA_DIR))
    assert locate_data() == DATA_DIR
    with pytest.raises(DataError, match="no NGSIM merge data in .*it does not hold df1.csv"):
        locate_data(tmp_path)  # an explicit path that lacks the files never falls back


def test_a_file_failing_its_checksum_is_refused(tmp_path):
    for name in ("df1.csv", "df2.csv", "df3.csv"):
        shutil.copy(DATA_DIR / name, tmp_path / name)
    verify_checksums(tmp_path)
    with open(tmp_path / "df2.csv", "a") as fh:
        fh.write("\n")
    with pytest.raises(DataError, match="df2.csv fails its sha256 check"):
        load_merges(tmp_path)


@pytest.fixture()
def small_table():
    return pd.read_csv(DATA_DIR / "df1.csv").iloc[:60].reset_index(drop=True)


def write(df, tmp_path):
    path = tmp_path / "bad.csv"
    df.to_csv(path, index=False)
    return path


def test_small_file_round_trip(small_table, tmp_path):
    got = read_processed_csv(write(small_table, tmp_path))
    assert sum(m.n_frames + m.dropped_rows for m in got) == 60


def test_missing_column(small_table, tmp_path):
    with pytest.raises(DataError, match=r"bad.csv: missing column\(s\) front_gap"):
        read_processed_csv(write(small_table.drop(columns="front_gap"), tmp_path))


def test_nan_names_row_and_column(small_table, tmp_path):
    small_table.loc[17, "Local_Y"] = np.nan
    with pytest.raises(DataError, match=r"bad.csv: row 17 \(line 19\), column Local_Y: missing value"):
        read_processed_csv(write(small_table, tmp_path))


def test_text_in_a_numeric_column(small_table, tmp_path):
    small_table["v_Vel"] = small_table["v_Vel"].astype(object)
    small_table.loc[5, "v_Vel"] = "fast"
    with pytest.raises(DataError, match=r"row 5 \(line 7\), column v_Vel: not a number"):
        read_processed_csv(write(small_table, tmp_path))


def test_duplicate_row(small_table, tmp_path):
    dup = pd.concat([small_table.iloc[:10], small_table.iloc[9:10], small_table.iloc[10:]], ignore_index=True)
    with pytest.raises(DataError, match=r"row 10 \(line 12\), column Frame_ID: duplicate row"):
        read_processed_csv(write(dup, tmp_path))


def test_non_monotone_frames(small_table, tmp_path):
    swapped = small_table.copy()
    swapped.iloc[[20, 21]] = swapped.iloc[[21, 20]].to_numpy()
    with pytest.raises(DataError, match=r"row 21 \(line 23\), column Frame_ID: frames of Vehicle_ID .* not increasing"):
        read_processed_csv(write(swapped, tmp_path))


def test_file_in_metres(small_table, tmp_path):
    metres = small_table.copy()
    for c in ("Local_X", "Local_Y", "v_Length", "v_Width", "v_Vel", "v_Acc"):
        metres[c] = metres[c] * 0.3048
    with pytest.raises(DataError, match=r"column v_Length: values look like metres, not feet"):
        read_processed_csv(write(metres, tmp_path))


def test_missing_and_unreadable_file(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        read_processed_csv(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(DataError, match="not a readable CSV"):
        read_processed_csv(tmp_path / "empty.csv")


def test_merge_checks_its_array_shapes(merges):
    from dataclasses import replace

    m = merges[0]
    with pytest.raises(DataError, match=r"Merge df1:\d+: back_y has shape \(3,\), expected"):
        replace(m, back_y=np.zeros(3))


def test_lane5_centre_is_where_its_cars_drive(merges):
    # the lane grid's centre of lane 5: the median Local_X of the yielding and of the front records
    back = np.concatenate([m.back_x[m.back_present] for m in merges])
    front = np.concatenate([m.front_x[m.front_present] for m in merges])
    assert np.median(back) == pytest.approx(52.83, abs=0.01) and np.median(front) == pytest.approx(52.66, abs=0.01)
    assert LANE5_CENTRE_FT == pytest.approx(np.median(np.concatenate([back, front])), abs=0.1)
