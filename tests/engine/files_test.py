"""scenarios.files: the group write a sweep's records are made durable with, and the batch of records on it.

Every case checks the promise of the module: each file complete or absent, no temporary left behind, the
first failure named, and everything before it kept."""
from __future__ import annotations

import errno
import json
import os

import pytest

from scenarios import files
from scenarios.tools.sweep_records import RecordWriter


def _items(folder, n):
    return [(str(folder / f"f{i}.json"), f'{{"i": {i}}}'.encode() * (i + 1)) for i in range(n)]


def _left(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_group_is_written_whole_and_every_file_is_synced_before_any_rename(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(a, b):
        events.append(("replace", str(a)))
        real_replace(a, b)

    monkeypatch.setattr(files, "FSYNC", True)
    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    items = _items(tmp_path, 5)
    files.write_group(items)
    assert _left(tmp_path) == [f"f{i}.json" for i in range(5)]
    assert all(open(p, "rb").read() == data for p, data in items)
    # each temporary its own fsync (the promise does not rest on ext4), all of them before the first rename
    assert [e[0] for e in events] == ["fsync"] * 5 + ["replace"] * 5
    assert [e[1] for e in events[:5]] == [e[1] for e in events[5:]]
    assert len(set(e[1] for e in events[:5])) == 5


def test_a_failed_rename_names_the_first_file_not_in_place(tmp_path, monkeypatch):
    """Two failures, the open of item 3 and then the rename of item 1: the error names item 1, the first file
    that is not in place, and only item 0 is."""
    items = _items(tmp_path, 5)
    real_replace = os.replace

    def full(path):
        if str(path) == items[3][0]:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    def replace(a, b):
        if str(b) == items[1][0]:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real_replace(a, b)

    monkeypatch.setattr(files, "BEFORE_WRITE", full)
    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(files.WriteError) as err:
        files.write_group(items)
    assert err.value.filename == items[1][0] and err.value.placed == 1 and err.value.errno == errno.EIO
    assert _left(tmp_path) == ["f0.json"]


def test_a_close_that_reports_a_lost_write_fails_when_nothing_was_synced(tmp_path, monkeypatch):
    """Without fsync (HYDROSERVO_FSYNC=0) a write-back error shows only at the close (NFS): that file and the
    ones after it are not put in place."""
    items = _items(tmp_path, 3)
    real_close = os.close
    closing = []

    def close(fd):
        real_close(fd)
        closing.append(fd)
        if len(closing) == 2:
            raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(os, "close", close)
    with pytest.raises(files.WriteError) as err:
        files.write_group(items, sync=False)
    monkeypatch.setattr(os, "close", real_close)
    assert err.value.filename == items[1][0] and err.value.placed == 1
    assert _left(tmp_path) == ["f0.json"]


def test_an_interrupt_as_a_temporary_is_opened_leaves_nothing(tmp_path, monkeypatch):
    real_open = os.open

    def opened_then_interrupted(path, flags, mode=0o777):
        fd = real_open(path, flags, mode)
        os.close(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "open", opened_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        files.write_group(_items(tmp_path, 2))
    monkeypatch.setattr(os, "open", real_open)
    assert _left(tmp_path) == []


def test_a_group_replaces_older_files(tmp_path):
    (tmp_path / "f0.json").write_text("old")
    files.write_group(_items(tmp_path, 2))
    assert (tmp_path / "f0.json").read_bytes() == b'{"i": 0}'


@pytest.mark.parametrize("fail_at", [0, 2, 4])
def test_a_full_disk_keeps_the_files_before_it_and_names_the_file(tmp_path, monkeypatch, fail_at):
    items = _items(tmp_path, 5)

    def full(path):
        if str(path) == items[fail_at][0]:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(files, "BEFORE_WRITE", full)
    with pytest.raises(files.WriteError) as err:
        files.write_group(items)
    assert err.value.filename == items[fail_at][0] and err.value.errno == errno.ENOSPC
    assert err.value.placed == fail_at
    assert _left(tmp_path) == [f"f{i}.json" for i in range(fail_at)]


def test_a_failed_fsync_puts_nothing_after_it_in_place(tmp_path, monkeypatch):
    calls = []
    real = os.fsync

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        real(fd)

    monkeypatch.setattr(files, "FSYNC", True)
    monkeypatch.setattr(os, "fsync", fsync)
    items = _items(tmp_path, 5)
    with pytest.raises(files.WriteError) as err:
        files.write_group(items)
    assert err.value.filename == items[2][0] and err.value.placed == 2
    assert _left(tmp_path) == ["f0.json", "f1.json"]


def test_an_interrupt_mid_group_leaves_no_temporary(tmp_path, monkeypatch):
    items = _items(tmp_path, 4)

    def interrupt(path):
        if str(path) == items[3][0]:
            raise KeyboardInterrupt

    monkeypatch.setattr(files, "BEFORE_WRITE", interrupt)
    with pytest.raises(KeyboardInterrupt):
        files.write_group(items)
    assert _left(tmp_path) == []              # nothing renamed yet, and no temporary


def _result(i, ok=True):
    rec = dict(id=f"run{i}", scenario="s", settings=dict(x=i), metrics=dict(m=float(i)),
               status="ok" if ok else "failed")
    return dict(record=rec, csv="time,y\n0,1\n" if ok else None, meta=dict(columns=["time", "y"]) if ok else None)


def test_a_batch_of_records_is_written_in_order_with_its_index_lines(tmp_path):
    writer = RecordWriter(tmp_path, "study1")
    done = writer.write_batch([_result(0), _result(1, ok=False), _result(2)])
    writer.close()
    assert [r["id"] for r in done] == ["run0", "run1", "run2"]
    runs = tmp_path / "runs"
    assert _left(runs) == ["run0.csv", "run0.json", "run0.meta.json", "run1.failed.json", "run2.csv", "run2.json",
                           "run2.meta.json"]
    lines = [json.loads(x) for x in (tmp_path / "index.jsonl").read_text().splitlines()]
    assert [x["id"] for x in lines] == ["run0", "run1", "run2"] and {x["study"] for x in lines} == {"study1"}
    assert json.loads((runs / "run2.json").read_text())["metrics"] == dict(m=2.0)


def test_a_later_success_removes_the_earlier_failure(tmp_path):
    writer = RecordWriter(tmp_path)
    writer.write_batch([_result(0, ok=False)])
    assert writer.failed == {"run0"}
    writer.close()
    writer = RecordWriter(tmp_path)
    assert writer.failed == {"run0"}                  # read from the folder
    writer.write_batch([_result(0)])
    assert writer.failed == set()
    writer.close()
    assert "run0.failed.json" not in _left(tmp_path / "runs")


def test_an_unexpected_error_mid_batch_still_writes_the_runs_before_it(tmp_path):
    """Not a disk error (a result without its signals): the runs before it are written, counted in
    ``written``, and the error goes on to the caller."""
    writer = RecordWriter(tmp_path)
    broken = _result(1)
    broken["csv"] = None
    with pytest.raises(AttributeError) as err:
        writer.write_batch([_result(0), broken, _result(2)])
    writer.close()
    assert [r["id"] for r in err.value.written] == ["run0"]
    assert "run0.json" in _left(tmp_path / "runs") and "run1.json" not in _left(tmp_path / "runs")


@pytest.mark.parametrize("fail_on", ["run2.csv", "run2.json", "index.jsonl"])
def test_a_full_disk_mid_batch_keeps_the_runs_before_it(tmp_path, monkeypatch, fail_on):
    """The runs before the failed file are whole, counted as done (``written``) and in the index; the one that
    failed is not done, and neither is any after it."""
    seen = []

    def full(path):
        if path.name == fail_on:
            seen.append(path.name)
            if fail_on != "index.jsonl" or len(seen) == 3:       # the third index line
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    writer = RecordWriter(tmp_path)
    monkeypatch.setattr(files, "BEFORE_WRITE", full)
    with pytest.raises(files.WriteError) as err:
        writer.write_batch([_result(i) for i in range(4)])
    monkeypatch.setattr(files, "BEFORE_WRITE", None)
    writer.close()
    assert os.path.basename(err.value.filename) == fail_on
    written = [r["id"] for r in err.value.written]
    runs = _left(tmp_path / "runs")
    done = sorted(f[:-len(".json")] for f in runs if f.endswith(".json") and not f.endswith(".meta.json"))
    lines = [json.loads(x)["id"] for x in (tmp_path / "index.jsonl").read_text().splitlines()]
    if fail_on == "index.jsonl":
        assert written == done == ["run0", "run1", "run2", "run3"] and lines == ["run0", "run1"]
    else:
        assert written == done == lines == ["run0", "run1"]
    assert not [f for f in runs if files.is_temp(tmp_path / "runs" / f)]


def test_a_run_whose_signals_were_cut_is_not_done(tmp_path):
    """The record keeps its signals' sizes: a CSV or meta cut short (an OS crash before the page cache was
    written back) or grown makes the run one to do again; a record written before the sizes were kept still
    counts when its files are not empty."""
    from scenarios.tools.sweep_records import load_records

    writer = RecordWriter(tmp_path)
    writer.write_batch([_result(i) for i in range(4)])
    writer.close()
    runs = tmp_path / "runs"
    rec = json.loads((runs / "run0.json").read_text())
    assert rec["signal_bytes"] == [(runs / "run0.csv").stat().st_size, (runs / "run0.meta.json").stat().st_size]
    with open(runs / "run1.csv", "r+b") as fh:
        fh.truncate((runs / "run1.csv").stat().st_size - 1)
    with open(runs / "run2.meta.json", "ab") as fh:
        fh.write(b" ")
    old = json.loads((runs / "run3.json").read_text())
    del old["signal_bytes"]
    (runs / "run3.json").write_text(json.dumps(old))
    assert sorted(load_records(tmp_path)) == ["run0", "run3"]
