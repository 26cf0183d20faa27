"""Every file mapworld writes goes through mapworld.atomic: whole or not at all."""

import os

import pytest

from mapworld.atomic import atomic_open, copy_atomic, write_atomic, write_json


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "scores.csv"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="disk gone"), atomic_open(target, "w") as f:
        f.write("half of the new")
        raise RuntimeError("disk gone")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scores.csv"]


def test_a_finished_write_replaces_the_file_with_the_umask_permissions(tmp_path):
    previous = os.umask(0o022)
    try:
        write_json(tmp_path / "deep" / "summary.json", {"pdms": 0.5}, indent=1)
        write_atomic(tmp_path / "blob.bin", b"\x00\x01")
        copy_atomic(tmp_path / "blob.bin", tmp_path / "copy" / "blob.bin")
    finally:
        os.umask(previous)
    assert (tmp_path / "deep" / "summary.json").read_text() == '{\n "pdms": 0.5\n}'
    assert (tmp_path / "copy" / "blob.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "deep" / "summary.json").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_only_writing_modes_are_taken(tmp_path):
    with pytest.raises(ValueError, match="mode 'a'"), atomic_open(tmp_path / "x", "a"):
        pass
