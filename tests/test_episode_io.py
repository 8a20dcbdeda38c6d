"""Episode write/read: round trip, laziness, ground-truth separation, atomic writes."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from tacumi_transfer.episode import open_episode, read_episode, write_episode
from tacumi_transfer.episode.schema import SCHEMA_VERSION
from tacumi_transfer.errors import InputError


def test_round_trip_is_equal_including_images(episode, episode_path):
    back = read_episode(episode_path, ground_truth=True)
    assert set(back.streams) == set(episode.streams)
    for key, stream in episode.streams.items():
        np.testing.assert_array_equal(back.streams[key].timestamps, stream.timestamps)
        np.testing.assert_array_equal(
            back.streams[key].data, np.asarray(stream.data).astype(back.streams[key].data.dtype)
        )
    assert back.streams["left/tactile_image"].data.dtype == np.uint8
    assert back.metadata.platform == "handheld" and back.metadata.episode_id == "ep0"
    np.testing.assert_array_equal(back.labels.frame_class_ids, episode.labels.frame_class_ids)
    assert back.labels.segments == episode.labels.segments
    assert back.labels.triggers == episode.labels.triggers
    assert back.ground_truth["clock_offset_s"] == pytest.approx(0.037)
    assert back.ground_truth["payload"]["mass"] == pytest.approx(0.799)


def test_streams_are_read_lazily(episode_path):
    with open_episode(episode_path) as ep:
        stream = ep.stream("left/tactile_image")
        assert isinstance(stream.data, h5py.Dataset)
        assert stream.data[3].shape == (8, 10, 3)


def test_images_are_compressed_one_frame_per_chunk(episode_path):
    with h5py.File(episode_path, "r") as f:
        ds = f["streams/scene/camera_rgb/data"]
        assert ds.compression == "gzip"
        assert ds.chunks == (1, 8, 10, 3)


def test_ground_truth_is_not_loaded_unless_asked(episode_path):
    assert read_episode(episode_path).ground_truth is None


def test_schema_version_is_written(episode_path):
    with h5py.File(episode_path, "r") as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION


def test_failed_write_leaves_no_file(tmp_path, episode, monkeypatch):
    target = tmp_path / "out.h5"
    original = h5py.Group.create_dataset
    calls = {"n": 0}

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("simulated crash mid-write")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(RuntimeError):
        write_episode(target, episode)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_previous_file(tmp_path, episode, monkeypatch):
    target = write_episode(tmp_path / "out.h5", episode)
    before = target.read_bytes()
    monkeypatch.setattr(h5py.Group, "create_dataset", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("crash")))
    with pytest.raises(RuntimeError):
        write_episode(target, episode)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.h5"]


def test_unknown_stream_name_is_refused_before_writing(tmp_path, episode):
    from tacumi_transfer.episode import Stream

    episode.add(Stream("right", "not_a_stream", np.arange(3.0), np.zeros(3)))
    with pytest.raises(InputError, match="not_a_stream"):
        write_episode(tmp_path / "x.h5", episode)
    assert not (tmp_path / "x.h5").exists()


def test_segments_from_frames_cover_the_sequence():
    from tacumi_transfer.episode import Labels

    t = np.arange(6) * 0.06
    segs = Labels.segments_from_frames(t, np.array([0, 0, 1, 1, 1, 4]))
    assert [(s.class_id, round(s.start, 2), round(s.end, 2)) for s in segs] == [(0, 0.0, 0.12), (1, 0.12, 0.3),
                                                                                 (4, 0.3, 0.36)]


def test_manifest_round_trip_and_missing_file(tmp_path, episode):
    from tacumi_transfer.episode import DatasetManifest, ManifestEntry, read_manifest, write_manifest

    write_episode(tmp_path / "a.h5", episode)
    manifest = DatasetManifest(task="cable_mounting", domain="handheld",
                               episodes=[ManifestEntry(file="a.h5", split="train")])
    write_manifest(tmp_path, manifest)
    assert read_manifest(tmp_path).files(tmp_path, "train") == [tmp_path / "a.h5"]
    write_manifest(tmp_path, DatasetManifest(task="t", domain="handheld",
                                             episodes=[ManifestEntry(file="missing.h5", split="val")]))
    with pytest.raises(InputError, match="missing.h5"):
        read_manifest(tmp_path)


def test_images_deflated_in_parallel_are_the_chunks_hdf5_itself_writes(tmp_path):
    """The writer deflates frames on threads (direct chunk writes); HDF5's own pipeline must give the same bytes."""
    from helpers import make_episode

    from tacumi_transfer.episode import FrameSource, Stream

    rng = np.random.default_rng(3)
    frames = rng.integers(0, 40, (37, 24, 32, 3), dtype=np.uint8)  # compressible, an odd count
    ep = make_episode(0)
    ep.add(Stream("scene", "camera_rgb", np.arange(37) / 30.0, frames))
    ep.add(Stream("right", "tactile_image", np.arange(37) / 30.0, FrameSource(frames.shape, lambda: iter(frames))))
    path = write_episode(tmp_path / "ep.h5", ep)
    with h5py.File(tmp_path / "reference.h5", "w") as ref:
        expected = ref.create_dataset("d", data=frames, chunks=(1, 24, 32, 3), compression="gzip",
                                      compression_opts=4, shuffle=True)
        with h5py.File(path, "r") as f:
            for key in ("streams/scene/camera_rgb/data", "streams/right/tactile_image/data"):
                ds = f[key]
                assert ds.compression == "gzip" and ds.shuffle
                np.testing.assert_array_equal(ds[()], frames)
                for i in (0, 17, 36):
                    assert ds.id.read_direct_chunk((i, 0, 0, 0)) == expected.id.read_direct_chunk((i, 0, 0, 0))
