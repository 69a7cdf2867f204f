import os

import pytest
from hypothesis import given, settings, strategies as st
import torch

from adafuse.io.checkpoint import load, save_atomic


def test_round_trip_and_nested_folders(tmp_path):
    obj = {"model": {"w": torch.arange(6.0).reshape(2, 3)}, "epoch": 3, "history": [{"loss": 0.5, "name": "x"}]}
    path = save_atomic(obj, tmp_path / "a" / "b" / "last.pt")
    got = load(path)
    assert torch.equal(got["model"]["w"], obj["model"]["w"]) and got["epoch"] == 3 and got["history"] == obj["history"]
    assert os.listdir(path.parent) == ["last.pt"]  # no temp file left behind


class Unpicklable:
    def __reduce__(self):
        raise RuntimeError("boom")


def test_failed_save_keeps_the_old_file(tmp_path):
    path = tmp_path / "last.pt"
    save_atomic({"epoch": 1}, path)
    with pytest.raises(RuntimeError, match="boom"):
        save_atomic({"epoch": 2, "bad": Unpicklable()}, path)
    assert load(path)["epoch"] == 1
    assert os.listdir(tmp_path) == ["last.pt"]


def test_missing_checkpoint_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load(tmp_path / "nope.pt")


def test_weights_only_refuses_arbitrary_objects(tmp_path):
    torch.save({"x": Exception("not a tensor")}, tmp_path / "evil.pt")
    with pytest.raises(Exception):
        load(tmp_path / "evil.pt")


@settings(max_examples=80, deadline=None)
@given(st.one_of(st.binary(max_size=200), st.text(max_size=60).map(str.encode),
                 st.sampled_from([b"hi\n", b"PK\x03\x04", b"\x80\x02}q\x00.", b"\x80\x04\x95"])))
def test_any_bytes_load_or_raise_one_adafuse_error(tmp_path_factory, data):
    from adafuse.errors import AdafuseError

    path = tmp_path_factory.mktemp("ck") / "w.pt"
    path.write_bytes(data)
    try:
        load(path)
    except AdafuseError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
