import numpy as np
import pytest

from calibration.designs import standard_36
from calibration.errors import CalibrationInputError
from calibration.readings_csv import format_readings_csv, parse_readings_csv
from calibration.synthetic import Noise, SyntheticProbe, random_truth

HEAD = "alpha_deg,theta_deg,phi_deg,mx,my,mz"


def test_round_trip_keeps_every_number():
    rng = np.random.default_rng(0)
    r = SyntheticProbe(random_truth(rng), Noise(10, 0.002), rng=rng).readings(standard_36(), 3)
    back = parse_readings_csv(format_readings_csv(r), "x.csv")
    assert np.array_equal(back.mag, r.mag) and np.array_equal(back.acc, r.acc)
    np.testing.assert_allclose(back.theta, r.theta, atol=1e-15)
    assert back.n_attitudes == 36
    assert back.row[0] == 2 and back.row[-1] == 109  # line numbers in the file


def test_optional_columns_comments_and_extra_columns():
    text = "# bench 3\n" + HEAD + ",note,temp_c\n\n0,90,0,1,2,3,hello,21.5\n"
    r = parse_readings_csv(text)
    assert r.acc is None and r.temp_c is not None and r.temp_c[0] == 21.5
    assert r.row.tolist() == [4]


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "x.csv: no header row; expected columns alpha_deg,theta_deg,phi_deg,mx,my,mz"),
        ("alpha_deg,theta_deg,phi_deg,mx,my\n0,0,0,1,2\n", "x.csv: line 1: missing column 'mz'"),
        (HEAD + ",ax,ay\n", "x.csv: line 1: missing column 'az' (ax, ay, az go together)"),
        (
            HEAD + "\n0,0,0,1,2,3\n0,0,0,1,abc,3\n",
            "x.csv: line 3, column my: expected a number, got 'abc'",
        ),
        (
            HEAD + "\n0,0,0,1,NaN,3\n",
            "x.csv: line 2, column my: expected a finite number, got 'NaN'",
        ),
        (
            HEAD + "\n0,0,0,1,,3\n",
            "x.csv: line 2, column my: expected a number, got an empty field",
        ),
        (HEAD + "\n0,0,0,1,2\n", "x.csv: line 2: 5 fields, expected 6 as in the header (line 1)"),
        (HEAD + "\n0,190,0,1,2,3\n", "x.csv: line 2, column theta_deg: 190 is outside 0 to 180"),
        (HEAD + ",mx\n", "x.csv: line 1: column 'mx' appears twice"),
        (HEAD + "\n", "x.csv: no readings after the header (line 1)"),
    ],
)
def test_bad_input_names_file_line_and_column(text, message):
    with pytest.raises(CalibrationInputError) as info:
        parse_readings_csv(text, "x.csv")
    assert str(info.value).startswith(message)
    assert "\n" not in str(info.value)
