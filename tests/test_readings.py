import numpy as np
import pytest

from calibration.errors import CalibrationInputError
from calibration.readings import Readings
from calibration.reference import FieldReference


def test_attitudes_are_grouped_in_order_of_appearance():
    r = Readings.from_degrees([90, 90, 0, 0, 90], [45] * 5, [0] * 5, np.ones((5, 3)))
    assert list(r.attitude_id) == [0, 0, 1, 1, 0]
    first, angles, inv = r.attitudes()
    assert r.n_attitudes == 2
    np.testing.assert_allclose(
        np.degrees(angles[inv]), np.c_[[90, 90, 0, 0, 90], [45] * 5, [0] * 5]
    )
    assert list(r.row) == [0, 1, 2, 3, 4]


def test_bad_shapes_and_values_are_named():
    with pytest.raises(CalibrationInputError, match="mag has shape"):
        Readings.from_degrees([0, 1], [0, 1], [0, 1], np.ones((2, 2)))
    with pytest.raises(CalibrationInputError, match="mag has non-finite"):
        Readings.from_degrees([0], [0], [0], [[np.nan, 0, 0]])
    with pytest.raises(CalibrationInputError, match=r"dip_deg: expected a dip from -85 to 85 deg"):
        FieldReference(50_000, 95)
    with pytest.raises(CalibrationInputError, match=r"total_nt: expected a total field from 10000"):
        FieldReference(-1, 60)
