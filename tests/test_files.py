"""Atomic writes: the old file or the new one, and no temp file left behind."""

from __future__ import annotations

import json

import pytest

from edge.files import write_bytes_atomic, write_json_atomic


def test_replaces_whole_and_leaves_no_temp(tmp_path):
    p = tmp_path / "r.json"
    p.write_text("old")
    write_json_atomic(p, {"ok": True})
    assert json.loads(p.read_text()) == {"ok": True} and p.read_text().endswith("\n")
    assert [x.name for x in tmp_path.iterdir()] == ["r.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "r.json"
    p.write_text("old")
    with pytest.raises(TypeError):
        write_json_atomic(p, {"x": object()})  # not serialisable: fails before anything is written
    with pytest.raises(TypeError):
        write_bytes_atomic(p, "not bytes")  # fails inside the write: the temp file is removed
    assert p.read_text() == "old" and [x.name for x in tmp_path.iterdir()] == ["r.json"]


def test_a_folder_not_there_yet_is_created(tmp_path):
    p = tmp_path / "a" / "b" / "r.json"
    write_json_atomic(p, {"ok": True})
    assert json.loads(p.read_text()) == {"ok": True} and [x.name for x in p.parent.iterdir()] == ["r.json"]


def test_a_new_file_gets_the_umask_mode_not_mkstemps_0600(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        import importlib

        import edge.files as files
        importlib.reload(files)  # the module reads the umask once, at import
        files.write_bytes_atomic(tmp_path / "new.json", b"{}")
    finally:
        os.umask(old)
        importlib.reload(files)
    assert stat.S_IMODE((tmp_path / "new.json").stat().st_mode) == 0o644
