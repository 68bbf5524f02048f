"""Safe output files (ravencam.outputs): no overwrite without --overwrite, no link followed, one sentence."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from ravencam.errors import OutputError, RavencamError
from ravencam.outputs import atomic_output, open_output, output_dir, output_error, output_path, writing


def one_sentence(message: str) -> str:
    assert "\n" not in message and "Traceback" not in message and "Errno" not in message, message
    assert not re.search(r"\.\s+[A-Z]", message), f"more than one sentence: {message}"
    return message


def test_a_new_file_is_written(tmp_path):
    path = tmp_path / "run.jsonl"
    with open_output(path, "w", what="run log") as f:
        f.write_line('{"t_s": 0}\n')
    assert path.read_text() == '{"t_s": 0}\n'


def test_an_existing_file_is_kept_without_overwrite(tmp_path):
    path = tmp_path / "run.jsonl"
    path.write_text("precious\n")
    with pytest.raises(OutputError) as info:
        open_output(path, "w", what="run log")
    message = one_sentence(str(info.value))
    assert "--overwrite" in message and "run log" in message and str(path) in message
    assert info.value.errno == errno.EEXIST and isinstance(info.value, OSError)
    assert isinstance(info.value, RavencamError)
    assert path.read_text() == "precious\n"
    with pytest.raises(OutputError, match="--overwrite"):
        output_path(path, what="run log")
    with open_output(path, "w", what="run log", overwrite=True) as f:
        f.write("new\n")
    assert path.read_text() == "new\n"


@pytest.mark.parametrize("mode", ["w", "wb", "a", "ab"])
@pytest.mark.parametrize("overwrite", [False, True])
def test_a_symlink_is_never_followed(tmp_path, mode, overwrite):
    target = tmp_path / "target.txt"
    target.write_text("keep me\n")
    link = tmp_path / "run.jsonl"
    link.symlink_to(target)
    with pytest.raises(OutputError) as info:
        open_output(link, mode, what="run log", overwrite=overwrite)
    message = one_sentence(str(info.value))
    assert "symbolic link" in message and str(link) in message
    assert target.read_text() == "keep me\n" and link.is_symlink()


def test_a_dangling_symlink_is_refused_too(tmp_path):
    link = tmp_path / "out.png"
    link.symlink_to(tmp_path / "elsewhere.png")
    with pytest.raises(OutputError, match="symbolic link"):
        output_path(link, what="preview")
    assert not (tmp_path / "elsewhere.png").exists()


def test_a_missing_folder_is_named_or_created(tmp_path):
    path = tmp_path / "no" / "such" / "run.jsonl"
    with pytest.raises(OutputError) as info:
        open_output(path, "w", what="run log")
    message = one_sentence(str(info.value))
    assert "does not exist" in message and str(tmp_path / "no" / "such") in message
    with open_output(path, "w", what="run log", parents=True) as f:
        f.write("x\n")
    assert path.read_text() == "x\n"


def test_a_file_as_folder_and_a_folder_as_file(tmp_path):
    (tmp_path / "plain").write_text("")
    with pytest.raises(OutputError, match="is not a folder"):
        output_path(tmp_path / "plain" / "x.txt", what="report")
    with pytest.raises(OutputError, match="it is a folder") as info:
        open_output(tmp_path, "w", what="report", overwrite=True)
    one_sentence(str(info.value))
    with pytest.raises(OutputError, match="it is a file, not a folder"):
        output_dir(tmp_path / "plain", what="run folder")
    assert output_dir(tmp_path / "a" / "b", what="run folder").is_dir()


def test_a_300_character_name_is_one_sentence(tmp_path):
    path = tmp_path / ("n" * 300 + ".pt")
    for call in (
        lambda: output_path(path, what="checkpoint"),
        lambda: open_output(path, "wb", what="checkpoint"),
        lambda: output_dir(path, what="run folder"),
    ):
        with pytest.raises(OutputError) as info:
            call()
        message = one_sentence(str(info.value))
        assert "303 bytes long" in message and "255" in message and "…" in message
        assert info.value.errno == errno.ENAMETOOLONG
    deep = tmp_path / "/".join(["d" * 200] * 25)
    with pytest.raises(OutputError, match="the path is .* bytes long"):
        output_path(deep / "x.txt", what="report", parents=True)


def test_an_unwritable_folder_is_refused():
    folder = Path(tempfile.mkdtemp(dir="/tmp"))
    try:
        folder.chmod(0o555)
        code = (
            "import os, sys\n"
            "from ravencam.outputs import open_output\n"
            "from ravencam.errors import OutputError\n"
            "if os.geteuid() == 0: os.setgid(65534); os.setuid(65534)  # root may write anywhere\n"
            "try: open_output(sys.argv[1], 'w', what='run log')\n"
            "except OutputError as err: print(err)\n"
        )
        out = subprocess.run(
            [sys.executable, "-c", code, str(folder / "run.jsonl")],
            capture_output=True,
            text=True,
            check=True,
        )
        message = one_sentence(out.stdout.strip())
        assert message.endswith("is not writable") and str(folder) in message
    finally:
        folder.chmod(0o755)
        shutil.rmtree(folder)


def test_a_full_disk_is_one_sentence_and_closing_does_not_raise_again():
    with pytest.raises(OutputError) as info, open_output("/dev/full", "a", what="telemetry log") as f:
        f.write_line('{"t_s": 1}\n')
    message = one_sentence(str(info.value))
    assert message == "cannot write the telemetry log '/dev/full': the disk is full"
    assert info.value.errno == errno.ENOSPC and f.closed
    f = open_output("/dev/full", "wb", what="checkpoint")  # a device: written as it is, no --overwrite
    f.write(b"x" * 10)
    with pytest.raises(OutputError, match="the disk is full"):
        f.close()


def test_dev_null_takes_output_without_overwrite():
    with open_output("/dev/null", "w", what="report") as f:
        f.write_line("nothing\n")


def test_appending_starts_on_a_fresh_line_after_a_torn_one(tmp_path):
    path = tmp_path / "arm.jsonl"
    path.write_text('{"t_s": 1}\n{"t_s": 2, "ki')  # a writer killed mid-line
    with open_output(path, "a", what="telemetry log") as f:
        assert f.torn_line_ended
        f.write_line('{"t_s": 3}\n')
    lines = path.read_text().splitlines()
    assert lines == ['{"t_s": 1}', '{"t_s": 2, "ki', '{"t_s": 3}']
    with open_output(path, "a", what="telemetry log") as f:  # a whole last line: nothing added
        assert not f.torn_line_ended
        f.write_line('{"t_s": 4}\n')
    assert [json.loads(x)["t_s"] for x in path.read_text().splitlines()[2:]] == [3, 4]
    fresh = tmp_path / "new.jsonl"
    with open_output(fresh, "ab", what="telemetry log") as f:
        f.write_line(b"{}\n")
    assert fresh.read_bytes() == b"{}\n"


@pytest.mark.parametrize(
    "err_no, reason",
    [
        (errno.ENOSPC, "the disk is full"),
        (errno.ENAMETOOLONG, "the name is longer than the file system allows"),
        (errno.EACCES, "permission denied"),
        (errno.EROFS, "the file system is read-only"),
        (errno.ENOENT, "its folder does not exist"),
        (errno.EISDIR, "it is a folder"),
        (errno.EEXIST, "pass --overwrite"),
    ],
)
def test_os_errors_become_one_sentence(err_no, reason):
    error = output_error(OSError(err_no, os.strerror(err_no)), "out/x.png", what="preview")
    message = one_sentence(str(error))
    assert message.startswith("cannot write the preview 'out/x.png': ") and reason in message
    assert error.errno == err_no


def test_writing_translates_a_foreign_writer(tmp_path):
    with pytest.raises(OutputError, match=r"cannot write the preview .*: it is a folder"):
        with writing(tmp_path, what="preview"):
            open(tmp_path, "wb")


def test_atomic_output_moves_into_place_only_when_complete(tmp_path):
    path = tmp_path / "last.pt"
    with atomic_output(path, what="checkpoint") as f:
        f.write(b"one")
        assert not path.exists()
    assert path.read_bytes() == b"one" and oct(path.stat().st_mode & 0o777) != "0o600"
    with pytest.raises(OutputError, match="--overwrite"), atomic_output(path, what="checkpoint"):
        pass
    with pytest.raises(KeyError), atomic_output(path, what="checkpoint", overwrite=True) as f:
        f.write(b"half")
        raise KeyError("interrupted")
    assert path.read_bytes() == b"one" and sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]
    with atomic_output(path, what="checkpoint", overwrite=True) as f:
        f.write(b"two")
    assert path.read_bytes() == b"two"


def test_atomic_output_refuses_a_link_planted_while_writing(tmp_path):
    target = tmp_path / "victim"
    target.write_bytes(b"keep")
    path = tmp_path / "best.pt"
    for overwrite in (False, True):
        with pytest.raises(OutputError, match="symbolic link|exists already"):
            with atomic_output(path, what="checkpoint", overwrite=overwrite) as f:
                f.write(b"weights")
                path.symlink_to(target)
        assert target.read_bytes() == b"keep" and path.is_symlink()
        path.unlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["victim"]


def test_a_bad_mode_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="mode 'r'"):
        open_output(tmp_path / "x", "r", what="report")
