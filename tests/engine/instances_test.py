"""scenarios.instances.FMUFile: one read and one extraction per file and process, a new one for a new file."""
from __future__ import annotations

import os
import shutil

from scenarios.instances import FMUFile, InstancePool


def test_one_file_is_read_once_however_its_path_is_spelled(fmu_dir, tmp_path, monkeypatch):
    src = tmp_path / "Servovalve.fmu"
    shutil.copy(fmu_dir / "Servovalve.fmu", src)
    (tmp_path / "link.fmu").symlink_to(src)
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path)
    first = FMUFile.get(src)
    assert FMUFile.get(src) is first
    assert FMUFile.get(type(src)("Servovalve.fmu")) is first            # relative
    assert FMUFile.get(tmp_path / "sub" / ".." / "link.fmu") is first   # through a symlink
    assert first.md.modelName == "Servovalve"


def test_a_replaced_file_is_read_again(fmu_dir, tmp_path):
    path = tmp_path / "Component.fmu"
    shutil.copy(fmu_dir / "Servovalve.fmu", path)
    first = FMUFile.get(path)
    st = os.stat(path)
    shutil.copy(fmu_dir / "GearMotor.fmu", path)                        # another FMU at the same path,
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))                 # even with the old time stamp
    second = FMUFile.get(path)
    assert second is not first and second.md.modelName == "GearMotor"
    assert FMUFile.get(path) is second


def test_a_relative_path_follows_the_working_folder(fmu_dir, tmp_path, monkeypatch):
    for name, fmu in (("a", "Servovalve"), ("b", "GearMotor")):
        (tmp_path / name).mkdir()
        shutil.copy(fmu_dir / f"{fmu}.fmu", tmp_path / name / "X.fmu")
    monkeypatch.chdir(tmp_path / "a")
    assert FMUFile.get(type(tmp_path)("X.fmu")).md.modelName == "Servovalve"
    monkeypatch.chdir(tmp_path / "b")
    assert FMUFile.get(type(tmp_path)("X.fmu")).md.modelName == "GearMotor"


def test_a_file_rewritten_in_place_with_its_old_time_and_size_is_read_again(fmu_dir, tmp_path):
    """The same bytes written over the file (same inode, size and, restored, modification time): the change
    time tells, and the instance pool does not hand out the old file's instances for the new one."""
    path = tmp_path / "Component.fmu"
    shutil.copy(fmu_dir / "Servovalve.fmu", path)
    first = FMUFile.get(path)
    st = os.stat(path)
    data = path.read_bytes()
    with open(path, "r+b") as fh:                                       # in place: the inode stays
        fh.write(data)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert os.stat(path).st_ino == st.st_ino and os.stat(path).st_mtime_ns == st.st_mtime_ns
    second = FMUFile.get(path)
    assert second is not first
    assert InstancePool.key(second, "valve") != InstancePool.key(first, "valve")


def test_a_forked_child_forgets_the_parents_files(fmu_dir, tmp_path):
    path = tmp_path / "Servovalve.fmu"
    shutil.copy(fmu_dir / "Servovalve.fmu", path)
    FMUFile.get(path)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                                         # the child: its caches start empty
        os.write(w, b"%d" % (len(FMUFile._cache) + len(FMUFile._by_name)))
        os._exit(0)
    os.close(w)
    assert os.read(r, 16) == b"0"
    os.waitpid(pid, 0)
    assert FMUFile.get(path) is FMUFile.get(path)
