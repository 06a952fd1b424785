"""Record layouts are self-describing and round-trip by field name."""

import pytest

from fjr_control.topics import CONTROLLER_STATE_LAYOUT, GROUND_TRUTH_LAYOUT, Layout


@pytest.mark.parametrize("layout", [CONTROLLER_STATE_LAYOUT, GROUND_TRUTH_LAYOUT])
def test_pack_then_unpack_by_label(layout):
    values = {name: float(i) * 1.5 for i, name in enumerate(layout.fields)}
    data = layout.pack(values)
    assert Layout.unpack(layout.label, data) == values
    assert len(set(layout.fields)) == len(layout.fields)


def test_a_reader_survives_added_fields_and_refuses_foreign_labels():
    assert Layout.unpack("x:a,b,new", [1.0, 2.0, 3.0])["b"] == 2.0
    with pytest.raises(ValueError, match="not an fjr_control record"):
        Layout.unpack("plain", [1.0])
    with pytest.raises(ValueError, match="3 values for 2 fields"):
        Layout.unpack("x:a,b", [1.0, 2.0, 3.0])
    with pytest.raises(KeyError):
        GROUND_TRUTH_LAYOUT.pack({"t": 0.0})
