"""tagloc.errors: every message is one line."""

import pytest

from tagloc.errors import ConfigError, FormatError, InputError, TaglocError
from tagloc.markers.camera import load_camera_info


@pytest.mark.parametrize("cls", [TaglocError, ConfigError, FormatError, InputError])
def test_line_breaks_in_messages_are_escaped(cls):
    assert str(cls("camera a\nb: bad\r\n")) == "camera a\\nb: bad"
    assert str(cls("a\u2028b\x0bc")).splitlines() == [r"a\nb\nc"]


def test_camera_name_with_a_newline_gives_a_one_line_error(tmp_path):
    # Found by fuzzing load_camera_info: camera_name came from the file into the message.
    path = tmp_path / "cam.yaml"
    path.write_text('image_width: 0\nimage_height: 1\ncamera_name: "a\\nb"\n'
                    "camera_matrix: {data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}\n")
    with pytest.raises(FormatError) as info:
        load_camera_info(path)
    assert str(info.value).endswith(r"camera a\nb: width=0 must be a positive integer")
