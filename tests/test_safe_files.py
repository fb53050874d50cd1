from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from grasp_studio.safe_files import atomic_write, atomic_write_bytes, atomic_write_text


@pytest.fixture
def umask() -> Iterator[int]:
    """A known umask for the test, restored afterwards."""
    previous = os.umask(0o027)
    yield 0o027
    os.umask(previous)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_files_get_umask_permissions_not_mkstemps_0600(tmp_path: Path, umask: int) -> None:
    expected = 0o666 & ~umask

    def recreate_private(temporary: Path) -> None:
        # A writer that replaces the file with a 0600 one of its own (as mkstemp would).
        temporary.unlink()
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.write(descriptor, b"data")
        os.close(descriptor)

    assert _mode(atomic_write(tmp_path / "callback.bin", recreate_private)) == expected
    assert _mode(atomic_write_bytes(tmp_path / "bytes.bin", b"x")) == expected
    assert _mode(atomic_write_text(tmp_path / "sub" / "text.txt", "é")) == expected
    assert (tmp_path / "sub" / "text.txt").read_text(encoding="utf-8") == "é"


def test_a_failing_writer_leaves_no_temporary_and_the_old_file(tmp_path: Path) -> None:
    target = atomic_write_text(tmp_path / "plan.json", "old")

    def half_then_fail(temporary: Path) -> None:
        temporary.write_text("half")
        raise RuntimeError("disk full")

    def interrupted(temporary: Path) -> None:
        raise KeyboardInterrupt  # BaseException too: Ctrl-C mid-write

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(target, half_then_fail)
    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, interrupted)
    assert [p.name for p in tmp_path.iterdir()] == ["plan.json"]
    assert target.read_text() == "old"


def test_the_file_is_replaced_atomically(tmp_path: Path) -> None:
    target = atomic_write_bytes(tmp_path / "data.bin", b"old")
    reader = open(target, "rb")  # noqa: SIM115 - kept open across the replacement
    seen: dict[str, object] = {}

    def write(temporary: Path) -> None:
        # Mid-write: the target still holds the old content; the temporary lies beside it.
        seen["during"] = target.read_bytes()
        seen["temporary"] = temporary
        temporary.write_bytes(b"new")

    try:
        assert atomic_write(str(target), write) == target
        assert reader.read() == b"old"  # a reader of the old file is not disturbed
    finally:
        reader.close()
    temporary = seen["temporary"]
    assert isinstance(temporary, Path)
    assert temporary.parent == tmp_path and temporary.name.startswith(".data.bin.")
    assert temporary.name.endswith(".tmp")
    assert seen["during"] == b"old" and target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["data.bin"]


def test_temporary_names_are_unique_per_call(tmp_path: Path) -> None:
    names: list[str] = []
    for _ in range(3):
        atomic_write(tmp_path / "x", lambda temporary: names.append(temporary.name))
    assert len(set(names)) == 3


def test_stale_temporaries_of_killed_writers_are_removed_on_the_next_write(
    tmp_path: Path,
) -> None:
    import subprocess
    import sys

    target = atomic_write_text(tmp_path / "mug.labels.npz", "old")
    # A writer killed before its rename: its process is gone, its temporary stays.
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    stale = tmp_path / f".mug.labels.npz.{int(dead.stdout)}.0123456789ab.tmp"
    stale.write_bytes(b"half")
    # A live writer's temporary (this process) and another file's are left alone.
    live = tmp_path / f".mug.labels.npz.{os.getpid()}.ba9876543210.tmp"
    live.write_bytes(b"writing")
    other = tmp_path / f".cup.labels.npz.{int(dead.stdout)}.0123456789ab.tmp"
    other.write_bytes(b"half")
    atomic_write_text(target, "new")
    assert not stale.exists() and live.exists() and other.exists()
    assert target.read_text() == "new"


def test_a_folder_or_a_file_parent_is_refused_in_one_line(tmp_path: Path) -> None:
    from grasp_studio.errors import GraspStudioError

    with pytest.raises(GraspStudioError, match="is a folder"):
        atomic_write_text(tmp_path, "x")
    (tmp_path / "file").write_text("")
    with pytest.raises(GraspStudioError, match="parent of it is a file"):
        atomic_write_text(tmp_path / "file" / "plan.json", "x")


def test_only_regular_files_are_replaced_and_free_names_are_claimed_atomically(
    tmp_path: Path,
) -> None:
    """Devices, FIFOs, folders and symbolic links are refused and left as they were; an
    exclusive write never replaces a file that appeared at its name after it was chosen."""
    from grasp_studio.safe_files import NameTakenError, UnsafeTargetError

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    victim = atomic_write_text(tmp_path / "victim.txt", "keep me")
    link = tmp_path / "link.txt"
    link.symlink_to(victim)
    targets = [fifo, link, tmp_path]
    if os.access("/dev/null", os.W_OK):
        targets.append(Path("/dev/null"))
    for target in targets:
        before = os.lstat(target)
        with pytest.raises(UnsafeTargetError, match=r"folder|FIFO|symbolic link|device"):
            atomic_write_bytes(target, b"zip")
        after = os.lstat(target)
        assert (after.st_mode, after.st_ino, after.st_rdev) == (
            before.st_mode,
            before.st_ino,
            before.st_rdev,
        )
    assert victim.read_text() == "keep me" and link.is_symlink()

    # Another writer takes the name while this one writes: its file stays, ours is refused.
    chosen = tmp_path / "net-taught-1.safetensors"

    def meanwhile_another_writer(temporary: Path) -> None:
        temporary.write_bytes(b"ours")
        chosen.write_bytes(b"theirs")

    with pytest.raises(NameTakenError, match="never overwritten"):
        atomic_write(chosen, meanwhile_another_writer, exclusive=True)
    assert chosen.read_bytes() == b"theirs"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
    assert atomic_write_bytes(tmp_path / "new.bin", b"x", exclusive=True).read_bytes() == b"x"


def test_an_os_error_while_writing_names_the_file(tmp_path: Path) -> None:
    import errno as errno_codes

    from grasp_studio.safe_files import FileWriteError, is_disk_full

    def disk_full(temporary: Path) -> None:
        raise OSError(errno_codes.ENOSPC, "No space left on device")

    target = tmp_path / "plan.npz"
    with pytest.raises(FileWriteError, match=r"plan\.npz: cannot be written \(No space") as info:
        atomic_write(target, disk_full)
    assert is_disk_full(info.value) and not target.exists() and list(tmp_path.iterdir()) == []
