import hashlib
import json
import zipfile

import pytest

from adafuse.cli import main as cli_main
from adafuse.errors import AdafuseError, MissingDependencyError
from adafuse.models import store


def test_list_json_on_an_empty_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ADAFUSE_CACHE", str(tmp_path))
    assert cli_main(["models", "list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert set(rows) == set(store.MODELS) and {r["status"] for r in rows.values()} == {"missing"}


def test_model_file_missing_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("ADAFUSE_CACHE", str(tmp_path))
    with pytest.raises(MissingDependencyError, match="run: adafuse models fetch blazepose-full"):
        store.model_file("blazepose-full")
    with pytest.raises(AdafuseError, match="unknown model"):
        store.model_file("nope")


def _fake_wheel(path, payloads):
    with zipfile.ZipFile(path, "w") as zf:
        for member, data in payloads.items():
            zf.writestr(member, data)


def test_fetch_extracts_only_the_models_and_checks_them(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("ADAFUSE_CACHE", str(cache))
    spec = store.MODELS["blazepose-full"]
    payloads = {m: f"model {f}".encode() for f, m in spec.members.items()}
    payloads["mediapipe/__init__.py"] = b"# not a model"
    calls = []

    def fake_run(cmd, what):
        calls.append(cmd)
        _fake_wheel(f"{cmd[cmd.index('-d') + 1]}/mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl", payloads)

    monkeypatch.setattr(store, "_run", fake_run)
    with pytest.raises(AdafuseError, match="checksum"):  # the fake files are not the real models
        store.fetch("blazepose-full")
    assert "--no-deps" in calls[0] and store.MEDIAPIPE_PIN in calls[0]
    good = {f: hashlib.md5(payloads[m]).hexdigest() for f, m in spec.members.items()}
    monkeypatch.setitem(store.MODELS, "blazepose-full", store.ModelSpec(spec.name, spec.description, "pip", good, spec.members))
    dest = store.fetch("blazepose-full")
    assert sorted(p.name for p in dest.iterdir()) == sorted(spec.files)
    assert store.status("blazepose-full") == "ok"
    store.fetch("blazepose-full")  # cached: no second download
    assert len(calls) == 2
    (dest / "pose_detection.tflite").write_bytes(b"changed")
    assert store.status("blazepose-full") == "corrupt"
