"""atomic_write: the file appears whole or the old one stays, and no temporary file is left."""

from __future__ import annotations

import json
import stat
import threading

import pytest

from mira_common.atomic_file import atomic_write


def test_a_file_is_written_and_replaced_whole(tmp_path):
    path = tmp_path / "sub" / "record.json"
    with atomic_write(path, "w") as f:
        json.dump({"step": 1}, f)
        assert not path.exists(), "visible before the block ended"
    assert json.loads(path.read_text()) == {"step": 1}
    with atomic_write(path) as f:
        f.write(b'{"step": 2}')
    assert json.loads(path.read_text()) == {"step": 2}
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # readable by the cell's other users
    assert [p.name for p in path.parent.iterdir()] == ["record.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_nothing(tmp_path):
    path = tmp_path / "last.pt"
    path.write_bytes(b"old weights")
    with pytest.raises(RuntimeError, match="disk gone"):
        with atomic_write(path) as f:
            f.write(b"half of the new")
            raise RuntimeError("disk gone")
    assert path.read_bytes() == b"old weights"
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_writers_racing_for_one_file_leave_one_whole_file(tmp_path):
    path = tmp_path / "texture.png"
    payloads = [bytes([i]) * 200_000 for i in range(6)]

    def write(data: bytes) -> None:
        with atomic_write(path) as f:
            f.write(data)

    threads = [threading.Thread(target=write, args=(data,)) for data in payloads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert path.read_bytes() in payloads
    assert [p.name for p in tmp_path.iterdir()] == ["texture.png"]


def test_only_new_files_are_written():
    with pytest.raises(ValueError, match="new files only"):
        with atomic_write("/tmp/never", "ab"):
            pass


WRITER = """
import sys
from mira_common.atomic_file import atomic_write
blocks = [b"A" * (8 << 20), b"B" * (8 << 20)]
print("writing", flush=True)
i = 0
while True:
    with atomic_write(sys.argv[1]) as f:
        for k in range(0, 8 << 20, 1 << 20):  # in pieces, as a checkpoint is written
            f.write(blocks[i % 2][k : k + (1 << 20)])
    i += 1
"""


def test_a_writer_killed_at_any_moment_leaves_the_old_file_or_the_new_one(tmp_path):
    """SIGKILL of a process rewriting an 8 MiB file, at twelve random moments: each time the file
    is one whole version, never a mix or a stub (a leftover temporary file may stay, hidden)."""
    import os
    import random
    import signal
    import subprocess
    import sys
    import time

    target = tmp_path / "checkpoint.pt"
    rng = random.Random(7)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    for _ in range(12):
        writer = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE, env=env)
        assert writer.stdout.readline().strip() == b"writing"
        time.sleep(rng.uniform(0.0, 0.6))
        writer.send_signal(signal.SIGKILL)
        writer.wait(10)
        if target.exists():
            data = target.read_bytes()
            assert len(data) == 8 << 20 and data.count(data[:1]) == len(data), "a torn file"
    assert target.exists(), "no write ever finished in 12 tries: the test proved nothing"
