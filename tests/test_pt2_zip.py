"""A .pt2 is a zip that torch extracts before it loads the shared library inside: every member is
checked before torch sees the file (drift_edge.backends.pt2.runtime.check_pt2_zip). Constructed archives,
no compiler needed."""
from __future__ import annotations

import io
import stat
import zipfile

import pytest

from drift_edge.errors import BadInput
from drift_edge.backends.pt2.runtime import load_pt2


def archive(members, **kw) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=kw.get("compression", zipfile.ZIP_STORED)) as z:
        for m in members:
            if isinstance(m, zipfile.ZipInfo):
                z.writestr(m, b"x")
            else:
                name, data = m
                z.writestr(name, data)
    return buf.getvalue()


def info(name, mode=None, flags=0):
    i = zipfile.ZipInfo(name)
    if mode is not None:
        i.external_attr = mode << 16
    i.flag_bits |= flags
    return i


@pytest.mark.parametrize("name", ["../escape.so", "model/../../escape.so", "/etc/cron.d/x", "model\\..\\x.so",
                                  "C:/x.so", "model/./x", "nul\x00.so"])
def test_member_names_that_leave_the_extraction_folder_are_refused(name):
    # zipfile will not write a NUL in a name: write a same-length name and patch the bytes
    stand_in = name.replace("\x00", "A")
    raw = archive([("model/data/version", b"1"), (stand_in, b"payload")])
    raw = raw.replace(stand_in.encode(), name.encode())
    with pytest.raises(BadInput, match="not a plain relative path"):
        load_pt2(raw)


def test_a_symlink_member_is_refused():
    with pytest.raises(BadInput, match="not a regular file or folder"):
        load_pt2(archive([info("model/data/lib.so", mode=stat.S_IFLNK | 0o777)]))


def test_a_duplicate_member_is_refused():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z, pytest.warns(UserWarning):
        z.writestr("model/a", b"1")
        z.writestr("model/a", b"2")
    with pytest.raises(BadInput, match="appears twice"):
        load_pt2(buf.getvalue())


def test_a_zip_bomb_is_refused_before_anything_inflates():
    bomb = archive([("model/data/weights", b"\0" * (80 << 20))], compression=zipfile.ZIP_DEFLATED)
    assert len(bomb) < 1 << 20
    with pytest.raises(BadInput, match="zip bomb"):
        load_pt2(bomb)


def test_not_a_zip_is_one_clear_error(tmp_path):
    p = tmp_path / "model.pt2"
    p.write_bytes(b"definitely not a zip")
    with pytest.raises(BadInput, match="corrupt or not a .pt2 package"):
        load_pt2(p)
