"""Every class of bad data file or data location is a DataError that names what is wrong."""

import io
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.io import savemat

from safeopt.errors import DataError
from safeopt.merge.data import (
    CHECKSUMS,
    fetch_data,
    load_merges,
    locate_data,
    locate_data_source,
    read_merging_ids,
    read_processed_csv,
    verify_checksums,
)
from safeopt.merge.raw import SPREADSHEET_ROW_LIMIT, merges_from_raw, read_raw_csv
from tests.support.paths import DATA_DIR

MAT = (DATA_DIR / "merging_0750.mat").read_bytes()


@pytest.fixture(scope="module")
def table():
    return pd.read_csv(DATA_DIR / "df1.csv").iloc[:60].reset_index(drop=True)


def write(df, tmp_path, name="bad.csv"):
    df.to_csv(tmp_path / name, index=False)
    return tmp_path / name


@pytest.mark.parametrize(("column", "value"), [("Local_Y", np.inf), ("front_pos_Y", -np.inf), ("v_Vel", np.inf)])
def test_an_infinite_value_is_refused_like_nan(table, tmp_path, column, value):
    bad = table.copy()
    bad.loc[7, column] = value
    with pytest.raises(DataError, match=rf"bad.csv: row 7 \(line 9\), column {column}: infinite value \(-?inf\)"):
        read_processed_csv(write(bad, tmp_path))


@pytest.mark.parametrize("reader", [read_processed_csv, read_raw_csv])
def test_a_header_only_csv_is_refused(table, tmp_path, reader):
    with pytest.raises(DataError, match=r"bad.csv: no data rows \(the file holds only its header\)"):
        reader(write(table.iloc[:0], tmp_path))


def test_the_raw_reader_refuses_infinite_values(table, tmp_path):
    bad = table.copy()
    bad.loc[3, "Space_Hdwy"] = np.inf
    with pytest.raises(DataError, match=r"row 3 \(line 5\), column Space_Hdwy: infinite value"):
        read_raw_csv(write(bad, tmp_path))


def test_a_spreadsheet_truncated_public_file_is_refused(tmp_path):
    frames = np.arange(SPREADSHEET_ROW_LIMIT) % 8000 + 1
    with pytest.raises(DataError, match=r"exactly 1,048,575 data rows, a spreadsheet's row limit.*718-890 s of "
                                        r"the 900 s.*frames span 800 s"):
        merges_from_raw(pd.DataFrame({"Frame_ID": frames}), "trajectories-0750am-0805am.csv")
    path = tmp_path / "trajectories-0805am-0820am.csv"
    path.write_text("Vehicle_ID\n" + "1\n" * SPREADSHEET_ROW_LIMIT)
    with pytest.raises(DataError, match=r"trajectories-0805am-0820am.csv: exactly 1,048,575 data rows"):
        read_raw_csv(path)
    # one row fewer is not the truncation (it fails later, on its columns)
    with pytest.raises(DataError, match="missing column"):
        merges_from_raw(pd.DataFrame({"Frame_ID": frames[:-1]}), "short.csv")


def _mat(**variables) -> bytes:
    buf = io.BytesIO()
    savemat(buf, variables)
    return buf.getvalue()


BAD_MATS = {
    "garbage": (b"not a mat file" * 20, "not a readable MATLAB .mat file"),
    "empty": (b"", "not a readable MATLAB .mat file"),
    "truncated": (MAT[:200], "not a readable MATLAB .mat file"),
    "flipped bytes": (MAT[:300] + bytes([MAT[300] ^ 0xFF]) + MAT[301:], "not a readable MATLAB .mat file"),
    "no variable": (_mat(other=np.arange(3)), r"no variable 'merging' \(it holds \['other'\]\)"),
    "text ids": (_mat(merging=np.array(["a", "b"])), "must hold integer Vehicle_IDs"),
    "NaN ids": (_mat(merging=np.array([[1.0, np.nan]])), "must hold integer Vehicle_IDs"),
    "fractional ids": (_mat(merging=np.array([[1.5, 2.0]])), "must hold integer Vehicle_IDs"),
}


@pytest.mark.parametrize("case", list(BAD_MATS))
def test_a_bad_mat_file_is_a_data_error(tmp_path, case):
    content, match = BAD_MATS[case]
    (tmp_path / "merging_0750.mat").write_bytes(content)
    with pytest.raises(DataError, match=match):
        read_merging_ids(tmp_path / "merging_0750.mat")


def test_load_merges_reads_the_mat_through_the_checks(tmp_path):
    for name in ("df1.csv", "df2.csv", "df3.csv"):
        (tmp_path / name).symlink_to(DATA_DIR / name)
    (tmp_path / "merging_0750.mat").write_bytes(_mat(other=np.arange(3)))
    with pytest.raises(DataError, match="merging_0750.mat: no variable 'merging'"):
        load_merges(tmp_path, verify=False)
    assert read_merging_ids(DATA_DIR / "merging_0750.mat") == {m.vehicle_id for m in load_merges(DATA_DIR)[:116]}


@pytest.mark.parametrize(("field", "value", "match"), [
    ("x", np.inf, r"x\[0\] is inf; every value must be finite"),
    ("back_vel", np.nan, r"back_vel\[0\] is nan"),
    ("length", 0.0, "length must be a positive finite number of feet, got 0.0"),
    ("width", np.nan, "width must be a positive finite number of feet, got nan"),
])
def test_a_merge_built_in_code_checks_its_values(field, value, match):
    m = read_processed_csv(DATA_DIR / "df2.csv")[0]
    bad = value if np.ndim(getattr(m, field)) == 0 else np.r_[value, getattr(m, field)[1:]]
    with pytest.raises(DataError, match=match):
        replace(m, **{field: bad})


@pytest.mark.parametrize(("setting", "match"), [
    ("missing", r"SAFEOPT_DATA=.*missing\): no such folder"),
    ("file", r"SAFEOPT_DATA=.*file\): not a folder"),
    ("empty folder", "it does not hold df1.csv, df2.csv and df3.csv"),
])
def test_safeopt_data_that_does_not_hold_the_data_is_reported(monkeypatch, tmp_path, setting, match):
    target = {"missing": tmp_path / "missing", "file": tmp_path / "file", "empty folder": tmp_path}[setting]
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("SAFEOPT_DATA", str(target))
    with pytest.raises(DataError, match=match):
        locate_data()
    with pytest.raises(DataError, match=match):
        load_merges()
    # an explicit path still comes first
    assert locate_data_source(DATA_DIR) == ("the path given", DATA_DIR)


def test_a_missing_explicit_path_is_named(tmp_path):
    with pytest.raises(DataError, match=r"no NGSIM merge data in .*nowhere \(--data / the path given\): no such "
                                        "folder; get the data with `safeopt data fetch`"):
        locate_data(tmp_path / "nowhere")


@pytest.mark.parametrize(("folder", "names", "match"), [
    ("", ["df9.csv"], "df9.csv: not one of the data files with a known checksum"),
    ("", ["df1.csv"], r"df1.csv: no such file; get the data"),
    ("", None, "holds none of the data files .*; nothing to verify"),
    ("gone", None, "gone: no such folder; nothing to verify"),
])
def test_verify_checksums_never_passes_on_nothing(tmp_path, folder, names, match):
    with pytest.raises(DataError, match=match):
        verify_checksums(tmp_path / folder, names)


@pytest.mark.parametrize("template", ["file:///x/{nme}", "file:///x/{0}", "file:///x/{name"])
def test_fetch_refuses_a_source_that_is_not_a_name_template(tmp_path, template):
    with pytest.raises(DataError, match=r"source .* is not a URL template with \{name\} only"):
        fetch_data(tmp_path / "d", sources=(template,))
    assert list((tmp_path / "d").iterdir()) == []


def test_fetch_into_a_file_or_with_a_zero_timeout_is_refused(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(DataError, match=r"f/sub: cannot be used as the data folder \(Not a directory\); "
                                        "choose another --dest"):
        fetch_data(tmp_path / "f" / "sub")
    with pytest.raises(DataError, match="timeout_s must be > 0 seconds, got 0"):
        fetch_data(tmp_path / "d", timeout_s=0)
    with pytest.raises(DataError, match="sources must be a non-empty sequence of URL templates"):
        fetch_data(tmp_path / "d", sources=())
    assert len(CHECKSUMS) == 6 and not (tmp_path / "d").exists()
