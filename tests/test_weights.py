"""The one weights format (cbil_taichi/weights.py) that priors, PPO checkpoints and the MVAE share."""

import hashlib
import json

import numpy as np
import pytest

from cbil_taichi.errors import UserError
from cbil_taichi.weights import read_weights, weight_paths, write_weights

FMT = dict(format="cbil-test", version=3)
READ = dict(**FMT, what="test weights", fix="write them again")


def _write(tmp_path, **meta):
    arrays = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "step": np.array(4)}
    return write_weights(tmp_path / "m", arrays, {"note": "x", **meta}, **FMT)


def test_round_trip_without_pickles(tmp_path):
    npz, js = _write(tmp_path)
    assert (npz.name, js.name) == ("m.npz", "m.json")
    arrays, meta = read_weights(tmp_path / "m.npz", **READ)
    assert meta["note"] == "x" and meta["format"] == "cbil-test" and meta["format_version"] == 3
    assert meta["npz_sha256"] == hashlib.sha256(npz.read_bytes()).hexdigest()
    assert np.array_equal(arrays["w"], np.arange(6).reshape(2, 3)) and arrays["step"].shape == ()
    with np.load(npz, allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)
    assert weight_paths(tmp_path / "m") == weight_paths(tmp_path / "m.json") == (npz, js)


@pytest.mark.parametrize("damage, message", [
    (lambda npz, js: npz.unlink(), "not found"),
    (lambda npz, js: js.write_text("{broken"), "not valid JSON"),
    (lambda npz, js: js.write_text(json.dumps({**json.loads(js.read_text()), "format": "other"})), "is not a test weights"),
    (lambda npz, js: js.write_text(json.dumps({**json.loads(js.read_text()), "format_version": 2})), "format version 2"),
    (lambda npz, js: npz.write_bytes(npz.read_bytes()[:50]), "do not match"),
])
def test_damage_is_one_line_naming_the_file_and_the_fix(tmp_path, damage, message):
    npz, js = _write(tmp_path)
    damage(npz, js)
    with pytest.raises(UserError, match=message) as exc:
        read_weights(npz, **READ)
    assert "\n" not in str(exc.value) and "write them again" in str(exc.value)


def test_an_unreadable_archive_with_a_matching_hash(tmp_path):
    npz, js = _write(tmp_path)
    npz.write_bytes(b"not a zip")
    js.write_text(json.dumps({**json.loads(js.read_text()), "npz_sha256": hashlib.sha256(b"not a zip").hexdigest()}))
    with pytest.raises(UserError, match="cannot be read"):
        read_weights(npz, **READ)


def test_metadata_that_is_not_json_writes_nothing(tmp_path):
    with pytest.raises(TypeError):
        _write(tmp_path, bad=object())
    with pytest.raises(ValueError):
        _write(tmp_path, bad=float("nan"))
    assert list(tmp_path.iterdir()) == []
