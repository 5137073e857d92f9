"""casl.core.files: an output path is written where the user means, and refused before the work."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from casl.core.files import check_folder_writable, check_writable, write_atomically

CANNOT_CREATE = Path("/sys/casl-test.json")  # sysfs takes no new files, even from root


def test_a_symlink_keeps_pointing_at_its_target_which_gets_the_text(tmp_path):
    (tmp_path / "real.json").write_text("old")
    (tmp_path / "link.json").symlink_to("real.json")
    write_atomically(tmp_path / "link.json", "new")
    assert (tmp_path / "link.json").is_symlink()
    assert (tmp_path / "real.json").read_text() == "new"


def test_a_fifo_is_written_into_not_replaced(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    write_atomically(fifo, "through the pipe")
    reader.join(timeout=10)
    assert got == ["through the pipe"]
    assert fifo.is_fifo()


def test_a_folder_is_refused_by_its_name(tmp_path):
    for refuse in (check_writable, lambda p: write_atomically(p, "x")):
        with pytest.raises(IsADirectoryError, match="it is a folder"):
            refuse(tmp_path)


def test_a_missing_folder_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(OSError, match="does not exist"):
        check_writable(tmp_path / "nodir" / "m.json")
    assert list(tmp_path.iterdir()) == []


def test_a_writable_path_is_checked_without_leaving_a_file(tmp_path):
    check_writable(tmp_path / "m.json")
    check_folder_writable(tmp_path / "new" / "folder")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="needs Linux's sysfs")
def test_an_unwritable_place_is_named_never_the_temporary_file():
    for attempt in (check_writable, lambda p: write_atomically(p, "x")):
        with pytest.raises(OSError) as caught:
            attempt(CANNOT_CREATE)
        assert str(CANNOT_CREATE) in str(caught.value) and ".tmp" not in str(caught.value)
    with pytest.raises(OSError, match="cannot write into"):
        check_folder_writable(CANNOT_CREATE.parent / "out")
