"""Each bad input gives a one-line error naming file, stream and index, exit 2, input untouched."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import file_digest

from tacumi_transfer.cli.main import main


def _edit(path, fn):
    with h5py.File(path, "r+") as f:
        fn(f)


def _replace(f, name, data):
    del f[name]
    f.create_dataset(name, data=data)


def _nonmonotonic(f):
    ts = f["streams/right/tracker_pose/timestamps"][()]
    ts[20], ts[21] = ts[21], ts[20]
    _replace(f, "streams/right/tracker_pose/timestamps", ts)


def _duplicated(f):
    ts = f["streams/right/ft_wrench/timestamps"][()]
    ts[100] = ts[99]
    _replace(f, "streams/right/ft_wrench/timestamps", ts)


def _nan_sample(f):
    d = f["streams/right/ft_wrench/data"][()]
    d[1234, 2] = np.nan
    _replace(f, "streams/right/ft_wrench/data", d)


def _inf_timestamp(f):
    ts = f["streams/left/tracker_pose/timestamps"][()]
    ts[7] = np.inf
    _replace(f, "streams/left/tracker_pose/timestamps", ts)


def _gap(f):
    ts = f["streams/right/tracker_pose/timestamps"][()]
    ts[50:] += 0.5  # 30 frames at 60 Hz
    _replace(f, "streams/right/tracker_pose/timestamps", ts)


def _misshaped(f):
    _replace(f, "streams/right/ft_wrench/data", f["streams/right/ft_wrench/data"][:, :5])


def _missing_data(f):
    del f["streams/right/tracker_pose/data"]


def _length_mismatch(f):
    _replace(f, "streams/right/tracker_pose/data", f["streams/right/tracker_pose/data"][:-3])


def _schema(f):
    f.attrs["schema_version"] = 99


def _extra_not_json(f):
    f["metadata"].attrs["extra"] = "{not json"


def _labels_without_frames(f):
    del f["labels/frames"]


def _schema_not_a_number(f):
    f.attrs["schema_version"] = "abc"


def _rate_not_a_number(f):
    f["streams/right/ft_wrench"].attrs["rate_hz"] = "fast"


def _unknown_stream(f):
    f["streams/right"].copy("gripper_width", "gripper_width_x")


def _empty_stream(f):
    _replace(f, "streams/right/tracker_pose/timestamps", np.zeros(0))
    _replace(f, "streams/right/tracker_pose/data", np.zeros((0, 7)))


def _zero_quaternion(f):
    d = f["streams/left/tracker_pose/data"][()]
    d[5, 3:] = 0
    _replace(f, "streams/left/tracker_pose/data", d)


def _declared_10_gb(f):
    del f["streams/scene/camera_rgb/data"]
    f["streams/scene/camera_rgb"].create_dataset("data", shape=(180, 4000, 5000, 3), dtype="uint8",
                                                 chunks=(1, 100, 100, 3))


def _tracker_in_millimetres(f):
    d = f["streams/right/tracker_pose/data"][()]
    d[:, :3] = d[:, :3] * 1000 + 1000
    _replace(f, "streams/right/tracker_pose/data", d)


def _ft_in_millinewtons(f):
    _replace(f, "streams/right/ft_wrench/data", f["streams/right/ft_wrench/data"][()] * 1000)


def _labels_in_milliseconds(f):
    _replace(f, "labels/frames/timestamps", f["labels/frames/timestamps"][()] * 1000)


def _trigger_ending_at_inf(f):
    d = f["labels/triggers/right"][()]
    d[1]["end"] = np.inf
    _replace(f, "labels/triggers/right", d)


def _beside(f, name: str) -> str:
    """A second HDF5 file next to ``f`` holding ``f``'s F/T samples as ``/d`` (what a link could point at)."""
    other = Path(f.filename).with_name(name)
    with h5py.File(other, "w") as g:
        g["d"] = f["streams/right/ft_wrench/data"][()]
    return other.name


def _external_link(f):
    target = _beside(f, "elsewhere.h5")
    del f["streams/right/ft_wrench/data"]
    f["streams/right/ft_wrench/data"] = h5py.ExternalLink(target, "/d")


def _external_storage(f):
    data = f["streams/right/ft_wrench/data"][()]
    raw = Path(f.filename).with_name("elsewhere.bin")
    raw.write_bytes(data.tobytes())
    del f["streams/right/ft_wrench/data"]
    f.create_dataset("streams/right/ft_wrench/data", shape=data.shape, dtype=data.dtype,
                     external=[(str(raw), 0, data.nbytes)])


def _virtual_dataset(f):
    data = f["streams/right/ft_wrench/data"]
    shape, dtype = data.shape, data.dtype
    target = _beside(f, "elsewhere.h5")
    layout = h5py.VirtualLayout(shape=shape, dtype=dtype)
    layout[:] = h5py.VirtualSource(target, "d", shape=shape)
    del f["streams/right/ft_wrench/data"]
    f.create_virtual_dataset("streams/right/ft_wrench/data", layout)


CASES = {
    "external link to another file": (_external_link, "stream streams/right/ft_wrench/data",
                                      "external link to 'elsewhere.h5'"),
    "data in external raw storage": (_external_storage, "stream streams/right/ft_wrench/data", "external file(s)"),
    "virtual dataset mapping another file": (_virtual_dataset, "stream streams/right/ft_wrench/data",
                                             "virtual dataset mapping ['elsewhere.h5']"),
    "label frames in milliseconds": (_labels_in_milliseconds, "stream labels/frames", "label frames span"),
    "trigger interval ending at inf": (_trigger_ending_at_inf, "stream labels/triggers/right, index 1", "not finite"),
    "metadata extra not JSON": (_extra_not_json, "stream metadata/extra", "not valid JSON"),
    "labels without frames": (_labels_without_frames, "stream labels", "lacks its 'frames'"),
    "schema version not a number": (_schema_not_a_number, "", "schema version 'abc' is not a number"),
    "rate not a number": (_rate_not_a_number, "stream right/ft_wrench", "rate_hz attribute 'fast'"),
    "unknown stream name": (_unknown_stream, "stream right/gripper_width_x", "unknown stream name"),
    "empty stream": (_empty_stream, "stream right/tracker_pose", "empty"),
    "zero quaternion": (_zero_quaternion, "stream left/tracker_pose, index 5", "quaternion norm"),
    "declared size far beyond the file": (_declared_10_gb, "stream scene/camera_rgb", "declares 10300 MiB"),
    "tracker in millimetres": (_tracker_in_millimetres, "stream right/tracker_pose, index 0", "millimetres"),
    "F/T in millinewtons": (_ft_in_millinewtons, "stream right/ft_wrench, index", "implausible"),
    "non-monotonic timestamps": (_nonmonotonic, "stream right/tracker_pose, index 21", "non-monotonic"),
    "duplicated timestamps": (_duplicated, "stream right/ft_wrench, index 100", "duplicated"),
    "NaN sample": (_nan_sample, "stream right/ft_wrench, index 1234", "NaN"),
    "inf timestamp": (_inf_timestamp, "stream left/tracker_pose, index 7", "NaN or inf"),
    "gap": (_gap, "stream right/tracker_pose, index 50", "gap"),
    "mis-shaped stream": (_misshaped, "stream right/ft_wrench", "sample shape"),
    "missing dataset": (_missing_data, "stream right/tracker_pose", "missing 'data'"),
    "length mismatch": (_length_mismatch, "stream right/tracker_pose", "samples for"),
    "wrong schema version": (_schema, "", "schema version 99"),
}


def _run(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.err.strip()


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_episode_gives_one_line_error_and_exit_2(tmp_path, episode_path, capsys, case):
    edit, where, what = CASES[case]
    bad = tmp_path / "bad.h5"
    shutil.copy(episode_path, bad)
    _edit(bad, edit)
    digest = file_digest(bad)
    commands = [["info", str(bad), "--json"], ["validate", str(bad)],
                ["sync", str(bad), "--out", str(tmp_path / "synced.h5")]]
    for command in commands:
        code, err = _run(capsys, *command)
        assert code == 2, command
        assert len(err.splitlines()) == 1
        assert str(bad) in err and where in err and what in err, err
        assert "Traceback" not in err
    assert file_digest(bad) == digest
    assert not (tmp_path / "synced.h5").exists()


def test_not_hdf5(tmp_path, capsys):
    bad = tmp_path / "notes.h5"
    bad.write_text("this is not an HDF5 file\n")
    digest = file_digest(bad)
    code, err = _run(capsys, "info", str(bad))
    assert code == 2 and "not a readable HDF5 file" in err and str(bad) in err and len(err.splitlines()) == 1
    assert file_digest(bad) == digest


@pytest.mark.parametrize("keep", [0.3, 0.9])
def test_truncated_file(tmp_path, episode_path, capsys, keep):
    bad = tmp_path / "cut.h5"
    data = episode_path.read_bytes()
    bad.write_bytes(data[: int(len(data) * keep)])
    digest = file_digest(bad)
    code, err = _run(capsys, "validate", str(bad))
    assert code == 2 and str(bad) in err and len(err.splitlines()) == 1
    assert file_digest(bad) == digest


def test_missing_file(tmp_path, capsys):
    code, err = _run(capsys, "info", str(tmp_path / "nope.h5"))
    assert code == 2 and "no such file" in err


@pytest.mark.parametrize("limit", ["40", "inf"])
def test_info_validate_and_sync_accept_a_gap_within_the_limit_they_are_given(tmp_path, episode_path, capsys, limit):
    bad = tmp_path / "gappy.h5"
    shutil.copy(episode_path, bad)
    _edit(bad, _gap)  # a 31-period gap: refused by all three at the default (test above)
    out = tmp_path / "synced.h5"
    assert main(["validate", str(bad), "--max-gap-frames", limit]) == 0
    assert main(["info", str(bad), "--max-gap-frames", limit]) == 0
    capsys.readouterr()
    assert main(["sync", str(bad), "--out", str(out), "--max-gap-frames", limit, "--json"]) == 0
    streams = {s["key"]: s for s in json.loads(capsys.readouterr().out)["streams"]}
    assert streams["right/tracker_pose"]["longest_gap_s"] > 0.5  # reported, as the user allowed it


def test_a_gap_just_over_the_limit_is_refused_and_one_just_under_is_not(tmp_path, episode_path, capsys):
    bad = tmp_path / "gappy.h5"
    shutil.copy(episode_path, bad)
    _edit(bad, _gap)
    with h5py.File(bad) as f:
        gap = float(np.diff(f["streams/right/tracker_pose/timestamps"][()]).max())
        rate = float(f["streams/right/tracker_pose"].attrs.get("rate_hz", 60.0))
    frames = gap * rate
    assert main(["sync", str(bad), "--out", str(tmp_path / "a.h5"), "--max-gap-frames", f"{frames * 0.99:.6f}"]) == 2
    assert main(["sync", str(bad), "--out", str(tmp_path / "b.h5"), "--max-gap-frames", f"{frames * 1.01:.6f}"]) == 0
    assert not (tmp_path / "a.h5").exists() and (tmp_path / "b.h5").exists()


def test_sync_refuses_bad_input_and_writes_nothing(tmp_path, episode_path, capsys):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    out = tmp_path / "synced.h5"
    code, err = _run(capsys, "sync", str(bad), "--out", str(out))
    assert code == 2 and not out.exists()


def test_valid_episode_passes(episode_path, capsys):
    assert main(["validate", str(episode_path)]) == 0


@pytest.mark.parametrize("escape", ["dotdot", "absolute", "symlink"])
def test_a_manifest_naming_a_file_outside_its_folder_is_refused(tmp_path, episode_path, escape):
    from tacumi_transfer.episode.manifest import DatasetManifest, ManifestEntry, read_manifest, write_manifest
    from tacumi_transfer.errors import InputError

    folder = tmp_path / "dataset"
    folder.mkdir()
    outside = tmp_path / "outside.h5"
    shutil.copy(episode_path, outside)
    shutil.copy(episode_path, folder / "inside.h5")
    name = {"dotdot": "../outside.h5", "absolute": str(outside), "symlink": "link.h5"}[escape]
    if escape == "symlink":
        (folder / "link.h5").symlink_to(outside)
    entries = [ManifestEntry(file="inside.h5", split="train"), ManifestEntry(file=name, split="test")]
    write_manifest(folder, DatasetManifest(task="cable_mounting", domain="handheld", episodes=entries))
    with pytest.raises(InputError, match="outside the dataset folder") as exc:
        read_manifest(folder)
    assert exc.value.index == 1 and exc.value.stream == "episodes"
    entries[1] = ManifestEntry(file="inside.h5", split="test")  # the same manifest without the escape reads
    write_manifest(folder, DatasetManifest(task="cable_mounting", domain="handheld", episodes=entries))
    assert [p.name for p in read_manifest(folder).files(folder)] == ["inside.h5", "inside.h5"]
