"""The run's files: checkpoints, JSON documents and atomic writes, every damage refused with its message."""

from __future__ import annotations

import os

import numpy as np
import pytest


def test_a_checkpoint_loads_back_and_every_damage_is_refused_with_its_message(tmp_path):
    import json as _json

    from twsbr_gym.tuners.runtime.files import content_digest, load_checkpoint, save_checkpoint

    good = tmp_path / "good.json"
    save_checkpoint(good, {"iteration": 2, "best": [0.5, 1.5]})
    stored = _json.loads(good.read_text())
    assert stored["digest"] == content_digest({"iteration": 2, "best": [0.5, 1.5]})
    assert load_checkpoint(good) == {"iteration": 2, "best": [0.5, 1.5]}

    def refused(name: str, text: str | None) -> str:
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        with pytest.raises(ValueError) as info:
            load_checkpoint(path)
        return str(info.value)

    missing = tmp_path / "missing.json"
    assert refused("missing.json", None) == f"cannot read checkpoint {missing} (No such file or directory)"
    assert refused("bad.json", "{oops") == (
        f"{tmp_path / 'bad.json'}: not a twsbr checkpoint (checkpoint is not "
        "valid JSON (Expecting property name enclosed in double quotes at line 1))"
    )
    assert refused("list.json", "[1, 2]") == f"{tmp_path / 'list.json'}: not a twsbr checkpoint (no digest)"
    assert refused("nodigest.json", '{"iteration": 2}') == f"{tmp_path / 'nodigest.json'}: not a twsbr checkpoint (no digest)"
    edited = dict(stored, iteration=3)
    assert refused("edited.json", _json.dumps(edited)) == (
        f"{tmp_path / 'edited.json'}: the checkpoint's digest does not match its content (edited, damaged, or made "
        "with another run key); it cannot be resumed"
    )


def test_json_files_are_written_in_the_documented_form_and_never_half(tmp_path, monkeypatch):
    import hashlib
    import hmac
    import json as _json
    import stat

    from twsbr_gym.tuners.runtime.files import atomic_write, content_digest, write_json

    path = tmp_path / "doc.json"
    write_json(path, {"b": 1, "a": float("nan"), "c": np.float64(0.5)})
    assert path.read_text() == '{\n  "b": 1,\n  "a": null,\n  "c": 0.5\n}'  # indent 2, NaN as null, no newline
    write_json(path, {"b": 1, "a": 2}, indent=None, sort_keys=True, newline=True)
    assert path.read_text() == '{"a": 2, "b": 1}\n'
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o644
    with pytest.raises(TypeError):
        atomic_write(tmp_path / "bad.bin", "not bytes")  # a failed write leaves nothing behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["doc.json"]
    payload = {"z": [1, 2], "a": {"y": 0.5}}
    (tmp_path / "key").write_text("ab" * 32)
    (tmp_path / "key").chmod(0o600)
    monkeypatch.setenv("TWSBR_KEY_FILE", str(tmp_path / "key"))  # the canonical form, sealed under that key
    assert content_digest(payload) == hmac.new(b"\xab" * 32, b'{"a":{"y":0.5},"z":[1,2]}', hashlib.sha256).hexdigest()
    assert _json.loads(path.read_text()) == {"a": 2, "b": 1}


def test_an_atomic_write_goes_through_a_hidden_temporary_file_beside_its_target(tmp_path, monkeypatch):

    from twsbr_gym.tuners.runtime.files import atomic_write

    moves = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst: moves.append((src, dst)) or real(src, dst))
    target = tmp_path / "result.json"
    atomic_write(target, b"{}")
    ((src, dst),) = moves
    src = type(target)(src)
    assert dst == target and src.parent == target.parent  # a rename within one folder (one file system)
    assert src.name.startswith(".result.json.") and src.name.endswith(".tmp") and target.read_bytes() == b"{}"


def test_a_failed_atomic_write_raises_an_os_error_that_names_the_target_with_its_errno_and_message(tmp_path, monkeypatch):
    """A full disk keeps its errno and message and names the file being written (not the hidden
    temporary); an OSError without a message gives its text; nothing is left behind."""
    import errno

    from twsbr_gym.tuners.runtime.files import atomic_write

    target = tmp_path / "result.json"

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as info:
        atomic_write(target, b"{}")
    assert (info.value.errno, info.value.strerror, info.value.filename) == (errno.ENOSPC, "No space left on device", str(target))

    def bare(fd):
        raise OSError("the device went away")

    monkeypatch.setattr(os, "fsync", bare)
    with pytest.raises(OSError) as info:
        atomic_write(target, b"{}")
    assert (info.value.errno, info.value.strerror, info.value.filename) == (None, "the device went away", str(target))
    assert list(tmp_path.iterdir()) == []
